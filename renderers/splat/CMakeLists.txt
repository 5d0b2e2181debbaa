# Splatting: EWA footprints of the active voxels into image-aligned sheet buffers.
# Splatter.cc prepares frames (inputs, gradients, the leaves to splat) and registers the
# renderer; Records.cc builds the footprints and the voxel records; Sheets.cc
# sweeps the sheets of each image tile, templated per mode.
add_library(sparse_splat SHARED
  Splatter.cc
  Records.cc
  Sheets.cc)
add_library(sparse::splat ALIAS sparse_splat)
set_target_properties(sparse_splat PROPERTIES VERSION ${PROJECT_VERSION} EXPORT_NAME splat)
target_include_directories(sparse_splat PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(sparse_splat PUBLIC sparse::sparse PRIVATE sparse_warnings)
target_compile_options(sparse_splat PRIVATE -fno-math-errno)
install(TARGETS sparse_splat EXPORT sparseTargets
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR} RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(DIRECTORY include/sparse DESTINATION ${CMAKE_INSTALL_INCLUDEDIR} FILES_MATCHING PATTERN "*.h")
