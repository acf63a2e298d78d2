# The Python client (clients/python/deformd.py) against a real `deformd serve`.
find_package(Python3 3.9 REQUIRED COMPONENTS Interpreter)
add_test(NAME python_client
  COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/python_client_test.py
          $<TARGET_FILE:deformd> ${DEFORMD_TESTDATA_DIR}/bunny.off)
# It records the requests it sends for protocol_schema (tests/CMakeLists.txt).
set_tests_properties(python_client PROPERTIES TIMEOUT 120
  ENVIRONMENT "DEFORMD_RECORD_REQUESTS=${DEFORMD_RECORDED_REQUESTS}"
  FIXTURES_REQUIRED recorded_requests_reset
  FIXTURES_SETUP recorded_requests)
