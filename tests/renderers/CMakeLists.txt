find_package(GTest REQUIRED)
include(GoogleTest)
# Renderer tests: the conformance suite over every registered renderer, the session, and
# each renderer's own tests (which may read its private headers through its folder).
add_executable(sparse_render_tests
  TestConformance.cc
  TestRenderSession.cc
  raycast/TestRaycast.cc
  raycast/TestRaycastParts.cc
  raycast/TestRaycastFusion.cc
  raycast/TestRaycastReplay.cc
  raycast/TestRaycastSurface.cc
  raycast/TestRaycastLanes.cc
  TestModalityDefaults.cc
  splat/TestSplat.cc
  shearwarp/TestShearWarp.cc
  slice/TestSlice.cc)
target_include_directories(sparse_render_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/common
  ${PROJECT_SOURCE_DIR}/renderers/raycast ${PROJECT_SOURCE_DIR}/renderers/splat)
target_compile_definitions(sparse_render_tests PRIVATE SPARSE_SHARED_DATA_DIR="${SPARSE_SHARED_DATA_DIR}"
  SPARSE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
target_link_libraries(sparse_render_tests PRIVATE sparse::renderers GTest::gtest_main sparse_warnings)
gtest_discover_tests(sparse_render_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS render)
# The lane kernels define nothing but their kernel (tests/scripts/lane_symbols.sh).
add_test(NAME raycast.LaneObjectsDefineOnlyTheirKernel
  COMMAND bash ${PROJECT_SOURCE_DIR}/tests/scripts/lane_symbols.sh
    $<TARGET_OBJECTS:sparse_lanes_sse2> $<TARGET_OBJECTS:sparse_lanes_avx2> $<TARGET_OBJECTS:sparse_lanes_avx512>)
set_tests_properties(raycast.LaneObjectsDefineOnlyTheirKernel PROPERTIES LABELS render)
# The raycaster's tests again with the SSE2 lane kernel forced (the native ISA runs above).
# Not under the sanitizers: the SSE2 kernel reads the same voxels and tables as the native
# one, which the sanitized suite runs, and the second pass cost CI minutes.
if(NOT SPARSE_SANITIZERS)
  gtest_discover_tests(sparse_render_tests DISCOVERY_TIMEOUT 60 TEST_PREFIX "sse2:"
    TEST_FILTER "Raycast*:*/raycast"
    PROPERTIES LABELS render ENVIRONMENT SPARSE_ISA=sse2)
endif()
