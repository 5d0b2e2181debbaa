# libsparse: the core library (data model, scan readers, phantom). No renderer code.
add_library(sparse SHARED
  src/Modality.cc
  src/Study.cc
  src/Registration.cc
  src/DenseToGrid.cc
  src/RawReader.cc
  src/ItkReader.cc
  src/ScanData.cc
  src/ScanHeaders.cc
  src/ScanFrames.cc
  src/DicomCheck.cc
  src/Phantom.cc
  src/Camera.cc
  src/TransferFunction.cc
  src/Classifier.cc
  src/pipeline/Inputs.cc
  src/pipeline/Composite.cc
  src/pipeline/Channels.cc
  src/pipeline/Alignment.cc
  src/Scene.cc
  src/SceneFusion.cc
  src/Framing.cc
  src/Fusion.cc
  src/JointFunction.cc
  src/JointHistogram.cc
  src/Image.cc
  src/Gradient.cc
  src/Models.cc
  src/ModelCache.cc
  src/ModelStore.cc
  src/RenderSession.cc
  src/Renderer.cc
  src/Progress.cc
  src/Resources.cc
  src/OutputFile.cc
  src/VdbFile.cc
  src/Surface.cc
  src/PreIntegration.cc
  src/MeshReader.cc
  src/MeshCheck.cc
)
add_library(sparse::sparse ALIAS sparse)
set_target_properties(sparse PROPERTIES
  OUTPUT_NAME sparse
  VERSION ${PROJECT_VERSION}
  SOVERSION ${PROJECT_VERSION_MAJOR}.${PROJECT_VERSION_MINOR}
  EXPORT_NAME sparse)
target_include_directories(sparse PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<BUILD_INTERFACE:${CMAKE_CURRENT_BINARY_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(sparse
  PUBLIC OpenVDB::openvdb TBB::tbb
  PRIVATE ${ITK_LIBRARIES} assimp::assimp ZLIB::ZLIB BZip2::BZip2 PNG::PNG JPEG::JPEG OpenEXR::OpenEXR nlohmann_json::nlohmann_json sparse_warnings)
# ITK headers are used by src/ItkReader.cc only; keep them out of the public interface.
# (/usr/include is dropped from ITK's list: as -isystem it breaks libstdc++'s #include_next.)
set(SPARSE_ITK_INCLUDE_DIRS ${ITK_INCLUDE_DIRS})
list(REMOVE_ITEM SPARSE_ITK_INCLUDE_DIRS /usr/include)
set_source_files_properties(src/ItkReader.cc PROPERTIES INCLUDE_DIRECTORIES "${SPARSE_ITK_INCLUDE_DIRS}")

configure_file(include/sparse/Version.h.in ${CMAKE_CURRENT_BINARY_DIR}/include/sparse/Version.h @ONLY)

install(TARGETS sparse EXPORT sparseTargets
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(DIRECTORY include/sparse DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}
  FILES_MATCHING PATTERN "*.h")
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/include/sparse/Version.h
  DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/sparse)
