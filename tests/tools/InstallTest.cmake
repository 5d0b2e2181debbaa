# Install the build tree into a prefix, then configure, build and run examples/list_modalities
# against it with find_package(sparse), as an outside VDB pipeline would. A sanitizer build
# passes its flags on (SPARSE_EXAMPLE_FLAGS), since the library then needs their runtime.
file(REMOVE_RECURSE "${SPARSE_WORK_DIR}")
file(MAKE_DIRECTORY "${SPARSE_WORK_DIR}")
set(prefix "${SPARSE_WORK_DIR}/prefix")

function(run_step)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "step failed (${rc}): ${ARGN}\n${out}\n${err}")
  endif()
  set(step_output "${out}" PARENT_SCOPE)
endfunction()

run_step(${CMAKE_COMMAND} --install "${SPARSE_BUILD_DIR}" --prefix "${prefix}")
run_step(${CMAKE_COMMAND} -S "${SPARSE_EXAMPLE_DIR}" -B "${SPARSE_WORK_DIR}/build"
         -DCMAKE_PREFIX_PATH=${prefix} -DCMAKE_BUILD_TYPE=Release
         "-DCMAKE_CXX_FLAGS=${SPARSE_EXAMPLE_FLAGS}")
run_step(${CMAKE_COMMAND} --build "${SPARSE_WORK_DIR}/build")
run_step(${SPARSE_CONVERT} -q --phantom --phantom-scale 4 -o "${SPARSE_WORK_DIR}/phantom.vdb")
run_step("${SPARSE_WORK_DIR}/build/list_modalities" "${SPARSE_WORK_DIR}/phantom.vdb")
foreach(name CT MR PET labels)
  if(NOT step_output MATCHES "${name}")
    message(FATAL_ERROR "list_modalities did not list ${name}:\n${step_output}")
  endif()
endforeach()
message(STATUS "list_modalities output:\n${step_output}")
