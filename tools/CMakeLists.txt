# Shared scaffolding for the command tools: error reporting, exit codes, version.
add_library(sparse_toolsupport STATIC common/ToolSupport.cc)
target_include_directories(sparse_toolsupport PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/common)
target_link_libraries(sparse_toolsupport PUBLIC sparse::sparse CLI11::CLI11 PRIVATE sparse_warnings)

foreach(tool sparse_convert sparse_info)
  add_executable(${tool} ${tool}/main.cc)
  target_link_libraries(${tool} PRIVATE sparse_toolsupport nlohmann_json::nlohmann_json sparse_warnings)
  install(TARGETS ${tool} RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
endforeach()

add_executable(sparse_render sparse_render/main.cc)
target_link_libraries(sparse_render PRIVATE sparse_toolsupport sparse::renderers sparse_warnings)
install(TARGETS sparse_render RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

# The sampler's AVX2 gather baseline: built for AVX2, called only where the CPU has it.
add_library(sparse_bench_gather OBJECT sparse_bench/DenseGather.cc)
target_compile_options(sparse_bench_gather PRIVATE -mavx2)
target_link_libraries(sparse_bench_gather PRIVATE sparse_warnings)
add_executable(sparse_bench sparse_bench/main.cc $<TARGET_OBJECTS:sparse_bench_gather>)
target_link_libraries(sparse_bench PRIVATE sparse_toolsupport sparse::renderers sparse_warnings)
install(TARGETS sparse_bench RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
