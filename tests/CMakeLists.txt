add_subdirectory(libsparse)
add_subdirectory(tools)
