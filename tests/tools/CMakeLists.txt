find_package(GTest REQUIRED)
include(GoogleTest)

add_executable(sparse_tool_tests TestTools.cc TestHardening.cc
  TestBadInput.cc TestBadInputNan.cc TestBadInputDicom.cc TestBadInputStore.cc)
target_include_directories(sparse_tool_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/common)
target_compile_definitions(sparse_tool_tests PRIVATE
  SPARSE_SHARED_DATA_DIR="${SPARSE_SHARED_DATA_DIR}"
  SPARSE_CONVERT_EXE="$<TARGET_FILE:sparse_convert>"
  SPARSE_INFO_EXE="$<TARGET_FILE:sparse_info>"
  SPARSE_RENDER_EXE="$<TARGET_FILE:sparse_render>"
  SPARSE_BENCH_EXE="$<TARGET_FILE:sparse_bench>")
target_link_libraries(sparse_tool_tests PRIVATE sparse::sparse sparse_oiio ZLIB::ZLIB BZip2::BZip2 GTest::gtest_main nlohmann_json::nlohmann_json sparse_warnings)
add_dependencies(sparse_tool_tests sparse_convert sparse_info sparse_render sparse_bench)
gtest_discover_tests(sparse_tool_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS tools)

# An outside CMake project finds the installed library with find_package(sparse).
add_test(NAME install.find_package_example
  COMMAND ${CMAKE_COMMAND}
    -DSPARSE_BUILD_DIR=${PROJECT_BINARY_DIR}
    -DSPARSE_EXAMPLE_DIR=${PROJECT_SOURCE_DIR}/examples/list_modalities
    -DSPARSE_WORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/install_test
    -DSPARSE_CONVERT=$<TARGET_FILE:sparse_convert>
    "-DSPARSE_EXAMPLE_FLAGS=$<$<BOOL:${SPARSE_SANITIZE}>:-fsanitize=address,undefined>"
    -P ${CMAKE_CURRENT_SOURCE_DIR}/InstallTest.cmake)
set_tests_properties(install.find_package_example PROPERTIES LABELS install TIMEOUT 600)
