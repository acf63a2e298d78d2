find_package(GTest REQUIRED)
include(GoogleTest)

# deformd_add_test(NAME SOURCES... [LIBS libs...]): one GoogleTest program, its tests found by ctest.
# The requests the integration tests send (WsClient and http_request of the server harness, when
# DEFORMD_RECORD_REQUESTS names a file) are checked against the protocol's schemas by
# protocol_schema, which runs after every test that records (fixture recorded_requests); the
# file is emptied before them (fixture recorded_requests_reset).
set(DEFORMD_RECORDED_REQUESTS ${CMAKE_BINARY_DIR}/recorded-requests.jsonl)
add_test(NAME recorded_requests_reset
  COMMAND ${CMAKE_COMMAND} -E rm -f ${DEFORMD_RECORDED_REQUESTS})
set_tests_properties(recorded_requests_reset PROPERTIES FIXTURES_SETUP recorded_requests_reset)

# deformd_add_test(NAME SOURCES... [LIBS libs...] [RECORDS_REQUESTS]): a GoogleTest executable,
# each test a ctest. RECORDS_REQUESTS: its tests record the requests they send (above).
function(deformd_add_test name)
  cmake_parse_arguments(ARG "RECORDS_REQUESTS" "" "LIBS" ${ARGN})
  add_executable(${name} ${ARG_UNPARSED_ARGUMENTS})
  target_link_libraries(${name} PRIVATE ${ARG_LIBS} GTest::gtest GTest::gtest_main)
  target_include_directories(${name} PRIVATE ${CMAKE_SOURCE_DIR}/tests)
  target_compile_definitions(${name} PRIVATE
    DEFORMD_TESTDATA_DIR="${DEFORMD_TESTDATA_DIR}"
    DEFORMD_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
    DEFORMD_BINARY="$<TARGET_FILE:deformd>")
  add_dependencies(${name} deformd_testdata deformd)
  if(ARG_RECORDS_REQUESTS)
    gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600
      ENVIRONMENT "DEFORMD_RECORD_REQUESTS=${DEFORMD_RECORDED_REQUESTS}"
      FIXTURES_REQUIRED recorded_requests_reset
      FIXTURES_SETUP recorded_requests)
  else()
    gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
  endif()
endfunction()

add_subdirectory(core)
add_subdirectory(protocol)
add_subdirectory(app)
add_subdirectory(server)
add_subdirectory(load)
add_subdirectory(e2e)
add_subdirectory(bench)
add_subdirectory(clients)
