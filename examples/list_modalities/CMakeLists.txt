# A program outside the sparse tree that links the installed library.
cmake_minimum_required(VERSION 3.20)
project(list_modalities LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
find_package(sparse 0.1 REQUIRED)
add_executable(list_modalities main.cc)
target_link_libraries(list_modalities PRIVATE sparse::sparse)
