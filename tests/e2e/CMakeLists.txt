# Tests of the web client (web_client/):
#   web_client_unit  its pure parts (frames, normals, tokens, the edits sent again after a
#                    reconnect, the client against a scripted in-memory server; transform
#                    commands, keys, the weights decoder), no server
#   e2e_client       its protocol client from Node against a real `deformd serve`, without and
#                    with access tokens (edit, read, none), and the `editor:` line serve prints;
#                    update commands replayed bit for bit; protocol version 2 and 1 shapes
#   protocol_example_session  the example session of protocol/PROTOCOL.md replayed against a real
#                    `deformd serve` (curl and a WebSocket from Node), every answer compared with
#                    the documented one; it needs no web_client/dist
#   e2e_browser      the editor in headless Chromium (Debian's, driven by playwright-core from
#                    web_client/node_modules) against a real `deformd serve` on 127.0.0.1: the
#                    editor; pages of another origin that try to edit (servers without and with
#                    tokens); the editor with edit, read and no tokens. It saves screenshots in
#                    test-artifacts/ at the repository root.
#   e2e_browser_tools  the editor's tools in headless Chromium: transform modes and keys,
#                    selection, typed and gizmo transforms of several points (one command or
#                    gesture, bit for bit the API's), Esc, the master's rigid transform, the
#                    influence view, markers after rotates and twists, camera, layout at 800x600
#                    and 1280x720, notices, the GLB download.
#   e2e_browser_restart  the editor in the same Chromium across a server crash: SIGKILL, then
#                    `deformd serve` again on the same port and --data-dir; the page comes back
#                    at the same revision, undo and the edit log download work; an
#                    --ephemeral server's editor offers no edit log.
#   e2e_browser_shuffled  e2e_browser's editor suites with each suite's tests in another order
#                    (DEFORMD_E2E_SHUFFLE, a fixed seed it prints): no test needs another's state.
# DEFORMD_E2E_ONLY=TEXT runs only the tests whose name holds TEXT (tests/e2e/harness.js).
# web_client_build (npm run build) runs first: both e2e tests serve web_client/dist.
find_program(DEFORMD_NODE node)
if(NOT DEFORMD_NODE)
  message(FATAL_ERROR "the web client tests need node: run scripts/setup.sh")
endif()

# Builds web_client/dist once, before the tests that serve it (they may run in parallel).
find_program(DEFORMD_NPM npm)
add_test(NAME web_client_build
  COMMAND ${DEFORMD_NPM} run --silent build
  WORKING_DIRECTORY ${CMAKE_SOURCE_DIR}/web_client)
set_tests_properties(web_client_build PROPERTIES TIMEOUT 300 FIXTURES_SETUP web_client_dist)

# The sanitized build (DEFORMD_SANITIZE) keeps only e2e_client and protocol_example_session,
# which run the sanitized `deformd serve`: web_client_unit runs no native code, and e2e_browser
# drives the same server paths as e2e_client through a browser, at many times its cost. Both run
# in the Release build.
if(DEFORMD_SANITIZE)
  message(STATUS "web_client_unit and e2e_browser not added: sanitized build (they run in Release)")
else()
  add_test(NAME web_client_unit
    COMMAND ${DEFORMD_NODE} --test ${CMAKE_SOURCE_DIR}/web_client/test/unit.test.js
            ${CMAKE_SOURCE_DIR}/web_client/test/journal.test.js
            ${CMAKE_SOURCE_DIR}/web_client/test/tools.test.js)
  set_tests_properties(web_client_unit PROPERTIES TIMEOUT 60)
endif()

# Node 20 has a global WebSocket behind this flag.
add_test(NAME e2e_client
  COMMAND ${DEFORMD_NODE} --experimental-websocket --test ${CMAKE_CURRENT_SOURCE_DIR}/client.test.js)
# It records the requests it sends for protocol_schema (tests/CMakeLists.txt).
set_tests_properties(e2e_client PROPERTIES
  ENVIRONMENT "DEFORMD_BINARY=$<TARGET_FILE:deformd>;DEFORMD_RECORD_REQUESTS=${DEFORMD_RECORDED_REQUESTS}"
  FIXTURES_REQUIRED "web_client_dist;recorded_requests_reset"
  FIXTURES_SETUP recorded_requests
  TIMEOUT 120)

# In the sanitized build too: one server, a few dozen requests.
add_test(NAME protocol_example_session
  COMMAND ${DEFORMD_NODE} --experimental-websocket --test ${CMAKE_CURRENT_SOURCE_DIR}/example_session.test.js)
set_tests_properties(protocol_example_session PROPERTIES
  ENVIRONMENT "DEFORMD_BINARY=$<TARGET_FILE:deformd>"
  TIMEOUT 120)

if(DEFORMD_SANITIZE)
  return()
endif()
# Without chromium the browser tests are still added, and fail (the harness says what is
# missing): a missing browser must not pass as a shorter test run.
find_program(DEFORMD_CHROMIUM NAMES chromium chromium-browser PATHS /usr/bin)
if(NOT DEFORMD_CHROMIUM)
  message(WARNING "no chromium found: e2e_browser and e2e_browser_restart will fail (scripts/setup.sh --browser)")
  set(DEFORMD_CHROMIUM /usr/bin/chromium)
endif()
add_test(NAME e2e_browser
  COMMAND ${DEFORMD_NODE} --test ${CMAKE_CURRENT_SOURCE_DIR}/editor.test.js
  WORKING_DIRECTORY ${CMAKE_SOURCE_DIR})
set_tests_properties(e2e_browser PROPERTIES
  ENVIRONMENT "DEFORMD_BINARY=$<TARGET_FILE:deformd>;DEFORMD_CHROMIUM=${DEFORMD_CHROMIUM}"
  FIXTURES_REQUIRED web_client_dist
  TIMEOUT 300
  PROCESSORS 2)
add_test(NAME e2e_browser_tools
  COMMAND ${DEFORMD_NODE} --test ${CMAKE_CURRENT_SOURCE_DIR}/tools.test.js
  WORKING_DIRECTORY ${CMAKE_SOURCE_DIR})
set_tests_properties(e2e_browser_tools PROPERTIES
  ENVIRONMENT "DEFORMD_BINARY=$<TARGET_FILE:deformd>;DEFORMD_CHROMIUM=${DEFORMD_CHROMIUM}"
  FIXTURES_REQUIRED web_client_dist
  TIMEOUT 300
  PROCESSORS 2)
add_test(NAME e2e_browser_restart
  COMMAND ${DEFORMD_NODE} --test ${CMAKE_CURRENT_SOURCE_DIR}/restart.test.js
  WORKING_DIRECTORY ${CMAKE_SOURCE_DIR})
set_tests_properties(e2e_browser_restart PROPERTIES
  ENVIRONMENT "DEFORMD_BINARY=$<TARGET_FILE:deformd>;DEFORMD_CHROMIUM=${DEFORMD_CHROMIUM}"
  FIXTURES_REQUIRED web_client_dist
  TIMEOUT 200
  PROCESSORS 2)
# The same tests in another order (the seed is fixed, and printed with the order it gives).
add_test(NAME e2e_browser_shuffled
  COMMAND ${DEFORMD_NODE} --test ${CMAKE_CURRENT_SOURCE_DIR}/editor.test.js
  WORKING_DIRECTORY ${CMAKE_SOURCE_DIR})
set_tests_properties(e2e_browser_shuffled PROPERTIES
  ENVIRONMENT "DEFORMD_BINARY=$<TARGET_FILE:deformd>;DEFORMD_CHROMIUM=${DEFORMD_CHROMIUM};DEFORMD_E2E_SHUFFLE=20240611;DEFORMD_TEST_ARTIFACTS=${CMAKE_BINARY_DIR}/test-artifacts-shuffled"
  FIXTURES_REQUIRED web_client_dist
  TIMEOUT 300
  PROCESSORS 2)
