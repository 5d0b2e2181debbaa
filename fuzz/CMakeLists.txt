# libFuzzer targets over sparse's own parsers and checks, built with clang, ASan and UBSan
# (configure with CXX=clang++ -DSPARSE_FUZZ=ON -DSPARSE_SANITIZERS=address,undefined;
# scripts/fuzz.sh does it). The library part they reach is built here from libsparse's
# sources without ITK (Debian's ITK headers accept GCC only); the NIfTI, MetaImage and
# NRRD targets fuzz sparse's checks that run before ITK reads a file.
set(SPARSE_LIB ${PROJECT_SOURCE_DIR}/libsparse)
add_library(sparse_fuzz_core STATIC
  ${SPARSE_LIB}/src/Scene.cc
  ${SPARSE_LIB}/src/SceneFusion.cc
  ${SPARSE_LIB}/src/TransferFunction.cc
  ${SPARSE_LIB}/src/Classifier.cc
  ${SPARSE_LIB}/src/Framing.cc
  ${SPARSE_LIB}/src/Fusion.cc
  ${SPARSE_LIB}/src/JointFunction.cc
  ${SPARSE_LIB}/src/Image.cc
  ${SPARSE_LIB}/src/Camera.cc
  ${SPARSE_LIB}/src/Study.cc
  ${SPARSE_LIB}/src/Modality.cc
  ${SPARSE_LIB}/src/Registration.cc
  ${SPARSE_LIB}/src/Progress.cc
  ${SPARSE_LIB}/src/Resources.cc
  ${SPARSE_LIB}/src/OutputFile.cc
  ${SPARSE_LIB}/src/VdbFile.cc
  ${SPARSE_LIB}/src/ScanData.cc
  ${SPARSE_LIB}/src/ScanHeaders.cc
  ${SPARSE_LIB}/src/ScanFrames.cc
  ${SPARSE_LIB}/src/RawReader.cc
  ${SPARSE_LIB}/src/DenseToGrid.cc
  ${SPARSE_LIB}/src/MeshCheck.cc
  ${SPARSE_LIB}/src/DicomCheck.cc)
configure_file(${SPARSE_LIB}/include/sparse/Version.h.in ${CMAKE_CURRENT_BINARY_DIR}/include/sparse/Version.h @ONLY)
target_include_directories(sparse_fuzz_core PUBLIC ${SPARSE_LIB}/include ${CMAKE_CURRENT_BINARY_DIR}/include
  PRIVATE ${SPARSE_LIB}/src)
target_link_libraries(sparse_fuzz_core PUBLIC OpenVDB::openvdb TBB::tbb ZLIB::ZLIB BZip2::BZip2 PNG::PNG JPEG::JPEG OpenEXR::OpenEXR
  nlohmann_json::nlohmann_json)

set(SPARSE_FUZZ_TARGETS "")
function(sparse_fuzz_target name source)
  add_executable(${name} ${source})
  target_include_directories(${name} PRIVATE ${SPARSE_LIB}/src)
  target_link_libraries(${name} PRIVATE sparse_fuzz_core sparse_warnings)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  set(SPARSE_FUZZ_TARGETS ${SPARSE_FUZZ_TARGETS} ${name} PARENT_SCOPE)
endfunction()

sparse_fuzz_target(fuzz_scene fuzz_scene.cc)
sparse_fuzz_target(fuzz_transfer_function fuzz_transfer_function.cc)
sparse_fuzz_target(fuzz_registration fuzz_registration.cc)
sparse_fuzz_target(fuzz_raw fuzz_raw.cc)
sparse_fuzz_target(fuzz_study fuzz_study.cc)
sparse_fuzz_target(fuzz_mesh fuzz_mesh.cc)
sparse_fuzz_target(fuzz_lookup_image fuzz_lookup_image.cc)
sparse_fuzz_target(fuzz_dicom fuzz_dicom.cc)
foreach(format nifti metaimage nrrd)
  sparse_fuzz_target(fuzz_${format} fuzz_scan_headers.cc)
endforeach()
target_compile_definitions(fuzz_nifti PRIVATE SPARSE_FUZZ_FORMAT=0)
target_compile_definitions(fuzz_metaimage PRIVATE SPARSE_FUZZ_FORMAT=1)
target_compile_definitions(fuzz_nrrd PRIVATE SPARSE_FUZZ_FORMAT=2)

# Seed maker (not a fuzzer): describes a real study in fuzz_study's text form.
add_executable(fuzz_describe_study fuzz_describe_study.cc)
target_link_libraries(fuzz_describe_study PRIVATE sparse_fuzz_core sparse_warnings)
