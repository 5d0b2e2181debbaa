# Shear-warp: a shear along the principal axis, sheared slices composited into an
# intermediate image, a 2D warp. ShearWarp.cc prepares frames (the lattice, the voxel
# records, the factorisation) and registers the renderer; Slices.cc composites the slices,
# templated per mode, and warps the intermediate image.
add_library(sparse_shearwarp SHARED
  ShearWarp.cc
  Slices.cc)
add_library(sparse::shearwarp ALIAS sparse_shearwarp)
set_target_properties(sparse_shearwarp PROPERTIES VERSION ${PROJECT_VERSION} EXPORT_NAME shearwarp)
target_include_directories(sparse_shearwarp PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(sparse_shearwarp PUBLIC sparse::sparse PRIVATE sparse_warnings)
target_compile_options(sparse_shearwarp PRIVATE -fno-math-errno)
install(TARGETS sparse_shearwarp EXPORT sparseTargets
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR} RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(DIRECTORY include/sparse DESTINATION ${CMAKE_INSTALL_INCLUDEDIR} FILES_MATCHING PATTERN "*.h")
