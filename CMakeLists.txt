cmake_minimum_required(VERSION 3.20)
# ITK's CMake package needs the C language enabled.
project(sparse VERSION 0.1.0 LANGUAGES C CXX
        DESCRIPTION "Direct multimodal volume rendering on OpenVDB")

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(SPARSE_BUILD_TESTS "Build the GoogleTest suites" ON)
option(SPARSE_BUILD_TOOLS "Build the command tools" ON)
option(SPARSE_USE_CCACHE "Compile through ccache when it is installed" ON)
option(SPARSE_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
# Sanitizers as -fsanitize takes them ("address,undefined", "thread"); SPARSE_SANITIZE=ON
# means "address,undefined". SPARSE_FUZZ builds the libFuzzer targets in fuzz/ (clang only).
set(SPARSE_SANITIZERS "" CACHE STRING "Sanitizers to build with, e.g. address,undefined or thread")
option(SPARSE_FUZZ "Build the libFuzzer targets (clang)" OFF)
if(SPARSE_SANITIZE AND NOT SPARSE_SANITIZERS)
  set(SPARSE_SANITIZERS "address,undefined")
endif()

if(SPARSE_USE_CCACHE)
  find_program(SPARSE_CCACHE ccache)
  if(SPARSE_CCACHE)
    set(CMAKE_CXX_COMPILER_LAUNCHER ${SPARSE_CCACHE})
    set(CMAKE_C_COMPILER_LAUNCHER ${SPARSE_CCACHE})
  endif()
endif()

if(SPARSE_SANITIZERS)
  add_compile_options(-fsanitize=${SPARSE_SANITIZERS} -fno-omit-frame-pointer)
  add_link_options(-fsanitize=${SPARSE_SANITIZERS})
  if(SPARSE_SANITIZERS MATCHES "undefined")
    add_compile_options(-fno-sanitize-recover=undefined)
  endif()
endif()
if(SPARSE_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "SPARSE_FUZZ needs clang (CXX=clang++)")
  endif()
  # Coverage for libFuzzer in every target; only the fuzz targets link its main.
  add_compile_options(-fsanitize=fuzzer-no-link
    -fsanitize-ignorelist=${CMAKE_CURRENT_SOURCE_DIR}/fuzz/ubsan.ignorelist)
endif()

include(GNUInstallDirs)

# OpenVDB ships its Find module in a non-standard place on Debian.
list(APPEND CMAKE_MODULE_PATH
  "${CMAKE_CURRENT_SOURCE_DIR}/cmake"
  "/usr/lib/${CMAKE_LIBRARY_ARCHITECTURE}/cmake/OpenVDB"
  "/usr/lib/x86_64-linux-gnu/cmake/OpenVDB")

find_package(OpenVDB REQUIRED COMPONENTS openvdb)
find_package(TBB REQUIRED)
find_package(ITK 5 REQUIRED COMPONENTS ITKCommon ITKIOImageBase ITKIONIFTI ITKIONRRD ITKIOMeta ITKIOGDCM)
find_package(ZLIB REQUIRED)
find_package(BZip2 REQUIRED)
# Images are encoded by the formats' own libraries (OpenImageIO only in tests, to read them back).
find_package(PNG REQUIRED)
find_package(JPEG REQUIRED)
find_package(OpenEXR 3 CONFIG REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(assimp REQUIRED)
# OpenImageIO's Debian CMake package points at OpenCV headers it does not depend on, so
# find the library directly.
find_path(SPARSE_OIIO_INCLUDE_DIR OpenImageIO/imageio.h REQUIRED)
find_library(SPARSE_OIIO_LIBRARY OpenImageIO REQUIRED)
find_library(SPARSE_OIIO_UTIL_LIBRARY OpenImageIO_Util REQUIRED)
add_library(sparse_oiio INTERFACE)
target_link_libraries(sparse_oiio INTERFACE ${SPARSE_OIIO_LIBRARY} ${SPARSE_OIIO_UTIL_LIBRARY})

# Warnings as an interface target, so our flags never leak into users' builds.
add_library(sparse_warnings INTERFACE)
target_compile_options(sparse_warnings INTERFACE -Wall -Wextra -Wno-deprecated-declarations)

if(SPARSE_FUZZ)
  # A fuzzing build holds the fuzz targets only (clang cannot compile the ITK reader here).
  add_subdirectory(fuzz)
  return()
endif()

add_subdirectory(libsparse)
add_subdirectory(renderers)
if(SPARSE_BUILD_TOOLS)
  add_subdirectory(tools)
  add_subdirectory(bench/volpack)
endif()

if(SPARSE_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

# --- install and find_package(sparse) export --------------------------------
include(CMakePackageConfigHelpers)
install(EXPORT sparseTargets NAMESPACE sparse:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/sparse)
configure_package_config_file(cmake/sparseConfig.cmake.in
  "${CMAKE_CURRENT_BINARY_DIR}/sparseConfig.cmake"
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/sparse)
write_basic_package_version_file("${CMAKE_CURRENT_BINARY_DIR}/sparseConfigVersion.cmake"
  COMPATIBILITY SameMinorVersion)
install(FILES
  "${CMAKE_CURRENT_BINARY_DIR}/sparseConfig.cmake"
  "${CMAKE_CURRENT_BINARY_DIR}/sparseConfigVersion.cmake"
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/sparse)
