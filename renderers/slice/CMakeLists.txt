# Slicing (3D-texture mapping): view-aligned (or half-angle) planes through the study's
# bricks. Slicer.cc prepares frames, keeps the bricks within the budget and orders the work;
# Planes.cc rasterises the planes into tiles, templated per mode, and resolves the image.
add_library(sparse_slice SHARED
  Slicer.cc
  Planes.cc)
add_library(sparse::slice ALIAS sparse_slice)
set_target_properties(sparse_slice PROPERTIES VERSION ${PROJECT_VERSION} EXPORT_NAME slice)
target_include_directories(sparse_slice PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(sparse_slice PUBLIC sparse::sparse PRIVATE sparse_warnings)
target_compile_options(sparse_slice PRIVATE -fno-math-errno)
install(TARGETS sparse_slice EXPORT sparseTargets
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR} RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(DIRECTORY include/sparse DESTINATION ${CMAKE_INSTALL_INCLUDEDIR} FILES_MATCHING PATTERN "*.h")
