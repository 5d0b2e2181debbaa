# One folder and one target per rendering algorithm; each registers itself with
# sparse::makeRenderer(name) when its library loads.
add_subdirectory(raycast)
add_subdirectory(splat)
add_subdirectory(shearwarp)
add_subdirectory(slice)

# Every renderer, for tools and tests that pick renderers by name: linked even though no
# symbol of theirs is referenced, so that their registrations run.
add_library(sparse_renderers INTERFACE)
add_library(sparse::renderers ALIAS sparse_renderers)
target_link_options(sparse_renderers INTERFACE "LINKER:--no-as-needed")
target_link_libraries(sparse_renderers INTERFACE sparse::raycast sparse::splat sparse::shearwarp sparse::slice)
set_target_properties(sparse_renderers PROPERTIES EXPORT_NAME renderers)
install(TARGETS sparse_renderers EXPORT sparseTargets)
