find_package(GTest REQUIRED)
include(GoogleTest)
add_executable(sparse_render_tests TestRaycast.cc TestRaycastParts.cc TestFusion.cc TestScene.cc TestRenderSession.cc)
target_include_directories(sparse_render_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/common)
target_compile_definitions(sparse_render_tests PRIVATE SPARSE_SHARED_DATA_DIR="${SPARSE_SHARED_DATA_DIR}"
  SPARSE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
target_link_libraries(sparse_render_tests PRIVATE sparse::raycast GTest::gtest_main sparse_warnings)
gtest_discover_tests(sparse_render_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS render)
