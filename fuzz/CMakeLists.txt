# libFuzzer targets (DEFORMD_FUZZ=ON: clang, ASan + UBSan, libFuzzer coverage in the libraries).
#   fuzz_frames       protocol::decode_frame
#   fuzz_mesh_obj, fuzz_mesh_off, fuzz_mesh_ply, fuzz_mesh_stl
#                     read_mesh of one format (mesh_fuzzer.cpp with DEFORMD_FUZZ_FORMAT)
#   fuzz_http         an HTTP request: Beast's request parser, then server::handle_http_request
#   fuzz_ws_command   a WebSocket text message: parse_client_message, then run_command
#   fuzz_stored       what the server reads back from its data directory: a log record, a
#                     snapshot (MeshEditor::load_state), the weights cache (decode_model)
# Seeds are in corpus/NAME/, inputs that once failed in regressions/NAME/, dictionaries in dict/
# (run_fuzzer.sh). For each target ctest runs every seed and regression input once
# (fuzz_NAME_inputs), then fuzzes from the seeds for DEFORMD_FUZZ_SECONDS (fuzz_NAME); a crash,
# leak, timeout or out-of-memory fails the test. scripts/fuzz.sh fuzzes for longer and saves what
# it finds in regressions/.

set(DEFORMD_FUZZ_SECONDS 6 CACHE STRING "Seconds each fuzz target runs in ctest")
set(DEFORMD_FUZZ_RUNNER ${CMAKE_CURRENT_SOURCE_DIR}/run_fuzzer.sh)

# deformd_add_fuzzer(NAME SOURCE [LIBS libs...] [DEFINITIONS defs...]): the executable
# fuzz_NAME and its two tests.
function(deformd_add_fuzzer name source)
  cmake_parse_arguments(ARG "" "" "LIBS;DEFINITIONS" ${ARGN})
  set(target fuzz_${name})
  add_executable(${target} ${source})
  target_link_libraries(${target} PRIVATE ${ARG_LIBS})
  target_compile_definitions(${target} PRIVATE ${ARG_DEFINITIONS})
  target_compile_options(${target} PRIVATE -fsanitize=fuzzer)
  target_link_options(${target} PRIVATE -fsanitize=fuzzer)
  add_test(NAME ${target}_inputs
           COMMAND ${DEFORMD_FUZZ_RUNNER} inputs $<TARGET_FILE:${target}> ${name})
  add_test(NAME ${target}
           COMMAND ${DEFORMD_FUZZ_RUNNER} fuzz $<TARGET_FILE:${target}> ${name}
                   ${DEFORMD_FUZZ_SECONDS} ${CMAKE_CURRENT_BINARY_DIR}/work/${name})
  set_tests_properties(${target}_inputs ${target} PROPERTIES TIMEOUT 300 LABELS fuzz)
endfunction()

deformd_add_fuzzer(frames frames_fuzzer.cpp LIBS deformd::protocol)
foreach(format obj off ply stl)
  deformd_add_fuzzer(mesh_${format} mesh_fuzzer.cpp
                     LIBS deformd::core DEFINITIONS DEFORMD_FUZZ_FORMAT=${format})
endforeach()
deformd_add_fuzzer(http http_fuzzer.cpp LIBS deformd::server)
deformd_add_fuzzer(ws_command ws_command_fuzzer.cpp LIBS deformd::server)
deformd_add_fuzzer(stored stored_fuzzer.cpp LIBS deformd::protocol deformd::core)
