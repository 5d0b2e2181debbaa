# Raycasting: OpenVDB VolumeRayIntersector per modality, uniform world-space steps.
# The private sources by job: spans and leaps (Spans, Proximity), volumes and bricks
# (Volume, Bricks), the monomodal march, the fused march, the ray record and its replay, the
# SIMD replay; Raycaster.cc prepares frames and registers the renderer.
add_library(sparse_raycast SHARED
  Raycaster.cc
  Monomodal.cc
  FusedMarch.cc
  RayRecord.cc
  ReplaySimd.cc
  Volume.cc
  Spans.cc
  Bricks.cc
  Proximity.cc)
add_library(sparse::raycast ALIAS sparse_raycast)
set_target_properties(sparse_raycast PROPERTIES VERSION ${PROJECT_VERSION} EXPORT_NAME raycast)
target_include_directories(sparse_raycast PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(sparse_raycast PUBLIC sparse::sparse PRIVATE sparse_warnings)
# sqrt and friends inline without errno bookkeeping (no code here reads errno).
target_compile_options(sparse_raycast PRIVATE -fno-math-errno)
install(TARGETS sparse_raycast EXPORT sparseTargets
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR} RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(DIRECTORY include/sparse DESTINATION ${CMAKE_INSTALL_INCLUDEDIR} FILES_MATCHING PATTERN "*.h")
