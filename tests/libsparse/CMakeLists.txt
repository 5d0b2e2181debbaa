find_package(GTest REQUIRED)
include(GoogleTest)


add_executable(sparse_tests
  TestModality.cc
  TestStudy.cc
  TestRawReader.cc
  TestItkReader.cc
  TestPhantom.cc
  TestSharedData.cc
  TestGradient.cc
  TestModels.cc
  TestModelStore.cc
  TestScene.cc
  TestFusion.cc
  TestJointFunction.cc
  TestJointHistogram.cc
  TestPipeline.cc
  TestRenderer.cc
  TestSurface.cc
  TestPreIntegration.cc
  TestScanFrames.cc
  TestScanData.cc
)
target_include_directories(sparse_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/common)
target_compile_definitions(sparse_tests PRIVATE
  SPARSE_SHARED_DATA_DIR="${SPARSE_SHARED_DATA_DIR}" SPARSE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
target_link_libraries(sparse_tests PRIVATE sparse::sparse GTest::gtest_main ${ITK_LIBRARIES} ZLIB::ZLIB BZip2::BZip2 sparse_warnings)
# TestItkReader.cc writes NRRD, MetaImage, NIfTI and DICOM files with ITK to read them back.
set(SPARSE_TEST_ITK_INCLUDE_DIRS ${ITK_INCLUDE_DIRS})
list(REMOVE_ITEM SPARSE_TEST_ITK_INCLUDE_DIRS /usr/include)
set_source_files_properties(TestItkReader.cc PROPERTIES INCLUDE_DIRECTORIES "${SPARSE_TEST_ITK_INCLUDE_DIRS}")
gtest_discover_tests(sparse_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS core)
