add_subdirectory(raycast)
