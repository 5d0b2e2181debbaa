# Where the real scans live; tests that need them skip with a message when absent.
set(SPARSE_SHARED_DATA_DIR "${PROJECT_SOURCE_DIR}/../shared/data" CACHE PATH
    "Folder of the shared real scans (../shared/data)")
add_subdirectory(libsparse)
add_subdirectory(renderers)
add_subdirectory(tools)
