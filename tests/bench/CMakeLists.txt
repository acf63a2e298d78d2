# bench_programs: the JavaScript benchmark programs of bench/ (bench_stream, bench_slow_client,
# bench_transport, bench_durability, bench_browser_editor) run for a second or a few rounds on
# the test bunny against the Release server: each exits 0 and prints its figures, without an
# error on deformd's side (tests/bench/bench_programs.test.js). The figures are not judged here.
# Release only, as the browser tests: bench_browser_editor drives Chromium, and the others run
# the same server paths as the load and e2e tests.
if(DEFORMD_SANITIZE)
  return()
endif()
add_test(NAME bench_programs
  COMMAND ${DEFORMD_NODE} --experimental-websocket --test ${CMAKE_CURRENT_SOURCE_DIR}/bench_programs.test.js
  WORKING_DIRECTORY ${CMAKE_SOURCE_DIR})
set_tests_properties(bench_programs PROPERTIES
  ENVIRONMENT "DEFORMD_BINARY=$<TARGET_FILE:deformd>;DEFORMD_MESH=${DEFORMD_TESTDATA_DIR}/bunny.off"
  FIXTURES_REQUIRED web_client_dist
  TIMEOUT 400
  PROCESSORS 2)

# bench_cpp_programs: the C++ benchmark programs of bench/ run on the test bunny (and their own
# small generated meshes): each exits 0 and prints its rows, every figure a number
# (tests/bench/bench_cpp_programs.test.js). Built in the Release build only (the sanitized build
# leaves the benchmarks out).
if(TARGET bench_twist)
  add_test(NAME bench_cpp_programs
    COMMAND ${DEFORMD_NODE} --test ${CMAKE_CURRENT_SOURCE_DIR}/bench_cpp_programs.test.js
    WORKING_DIRECTORY ${CMAKE_SOURCE_DIR})
  set_tests_properties(bench_cpp_programs PROPERTIES
    ENVIRONMENT "DEFORMD_BENCH_DIR=$<TARGET_FILE_DIR:bench_twist>;DEFORMD_MESH=${DEFORMD_TESTDATA_DIR}/bunny.off"
    TIMEOUT 400
    PROCESSORS 2)
endif()
