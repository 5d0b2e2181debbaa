# The VolPack peer of bench/shearwarp_vs_volpack.py, built where Debian's libvolpack1-dev is
# installed (scripts/setup.sh --bench).
find_path(SPARSE_VOLPACK_INCLUDE_DIR volpack.h)
find_library(SPARSE_VOLPACK_LIBRARY NAMES libvolpack.a volpack)
if(SPARSE_VOLPACK_INCLUDE_DIR AND SPARSE_VOLPACK_LIBRARY)
  add_executable(volpack_bench volpack_bench.c)
  target_include_directories(volpack_bench PRIVATE ${SPARSE_VOLPACK_INCLUDE_DIR})
  target_link_libraries(volpack_bench PRIVATE ${SPARSE_VOLPACK_LIBRARY} m)
  target_compile_options(volpack_bench PRIVATE -O2)
else()
  message(STATUS "VolPack not found: bench/volpack/volpack_bench is not built (scripts/setup.sh --bench installs it)")
endif()
