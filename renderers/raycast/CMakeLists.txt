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
  Proximity.cc
  lanes/Dispatch.cc)
add_library(sparse::raycast ALIAS sparse_raycast)
# The lane kernels (lanes/March.h): one source built once per instruction set with its own
# flags, linked into the library beside the baseline code; lanes/Dispatch.cc picks one at run
# time. They include no OpenVDB, TBB or standard-library template, so no inline function the
# baseline uses is ever compiled for AVX. No contraction into FMA: every lane computes the
# scalar loop's numbers.
foreach(isa IN ITEMS sse2 avx2 avx512)
  add_library(sparse_lanes_${isa} OBJECT lanes/March.cc)
  set_target_properties(sparse_lanes_${isa} PROPERTIES POSITION_INDEPENDENT_CODE ON)
  target_include_directories(sparse_lanes_${isa} PRIVATE ${PROJECT_SOURCE_DIR}/libsparse/include)
  target_link_libraries(sparse_lanes_${isa} PRIVATE sparse_warnings)
  target_compile_options(sparse_lanes_${isa} PRIVATE -ffp-contract=off -fno-math-errno)
  target_sources(sparse_raycast PRIVATE $<TARGET_OBJECTS:sparse_lanes_${isa}>)
endforeach()
target_compile_definitions(sparse_lanes_sse2 PRIVATE SPARSE_LANES_ISA=1)
target_compile_definitions(sparse_lanes_avx2 PRIVATE SPARSE_LANES_ISA=2)
target_compile_options(sparse_lanes_avx2 PRIVATE -mavx2 -mpopcnt)
target_compile_definitions(sparse_lanes_avx512 PRIVATE SPARSE_LANES_ISA=3)
# (GCC 12 warns of its own AVX-512 intrinsics' self-initialised temporaries.)
target_compile_options(sparse_lanes_avx512 PRIVATE -mavx512f -mavx512dq -mpopcnt -Wno-uninitialized -Wno-maybe-uninitialized)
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
