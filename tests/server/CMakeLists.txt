# Integration tests: the real `deformd serve` on 127.0.0.1, driven by Beast clients.
# The harness (server_harness.hpp) is compiled once: its Beast clients are heavy to instantiate.
add_library(deformd_test_server_harness STATIC server_harness.cpp)
target_link_libraries(deformd_test_server_harness PUBLIC deformd::core deformd::protocol
  Boost::system Threads::Threads GTest::gtest)
target_include_directories(deformd_test_server_harness PUBLIC ${CMAKE_SOURCE_DIR}/tests)
target_compile_definitions(deformd_test_server_harness
  PUBLIC BOOST_BEAST_USE_STD_STRING_VIEW
  PRIVATE DEFORMD_BINARY="$<TARGET_FILE:deformd>")
set(DEFORMD_SERVER_TEST_LIBS deformd_test_server_harness)
deformd_add_test(test_server_ws ws_test.cpp RECORDS_REQUESTS LIBS ${DEFORMD_SERVER_TEST_LIBS})
deformd_add_test(test_server_http http_test.cpp RECORDS_REQUESTS LIBS ${DEFORMD_SERVER_TEST_LIBS} TinyGLTF::TinyGLTF)
deformd_add_test(test_server_bad_inputs bad_inputs_test.cpp RECORDS_REQUESTS LIBS ${DEFORMD_SERVER_TEST_LIBS})
deformd_add_test(test_server_connections connections_test.cpp RECORDS_REQUESTS LIBS ${DEFORMD_SERVER_TEST_LIBS})
deformd_add_test(test_server_hardening hardening_test.cpp RECORDS_REQUESTS LIBS ${DEFORMD_SERVER_TEST_LIBS})
deformd_add_test(test_server_access access_test.cpp RECORDS_REQUESTS LIBS ${DEFORMD_SERVER_TEST_LIBS})
deformd_add_test(test_server_tls tls_test.cpp RECORDS_REQUESTS LIBS ${DEFORMD_SERVER_TEST_LIBS} OpenSSL::SSL)
deformd_add_test(test_server_nginx nginx_test.cpp RECORDS_REQUESTS LIBS ${DEFORMD_SERVER_TEST_LIBS} OpenSSL::SSL)
deformd_add_test(test_server_durability durability_test.cpp RECORDS_REQUESTS LIBS ${DEFORMD_SERVER_TEST_LIBS})
deformd_add_test(test_server_cluster cluster_test.cpp RECORDS_REQUESTS LIBS ${DEFORMD_SERVER_TEST_LIBS})
deformd_add_test(test_server_responsiveness responsiveness_test.cpp RECORDS_REQUESTS LIBS ${DEFORMD_SERVER_TEST_LIBS})
deformd_add_test(test_server_options options_test.cpp LIBS deformd::server)
deformd_add_test(test_server_pg_store pg_store_test.cpp LIBS deformd::server)
deformd_add_test(test_server_access_rules access_unit_test.cpp LIBS deformd::server)
deformd_add_test(test_server_http_download http_download_test.cpp LIBS deformd::server)
deformd_add_test(test_server_request_id request_id_test.cpp LIBS deformd::server)

# openapi_document: protocol/schema/openapi.json validated by @apidevtools/swagger-parser, its
# paths and methods against server/http_api.cpp's routes and a real `deformd serve` (what it
# answers, and real responses against the document's schemas with ajv). Node and its packages
# come from web_client/ (scripts/setup.sh; `npm ci` in web_client/).
find_program(DEFORMD_NODE node)
if(NOT DEFORMD_NODE)
  message(FATAL_ERROR "the OpenAPI document test needs node: run scripts/setup.sh")
endif()
add_test(NAME openapi_document
  COMMAND ${DEFORMD_NODE} --test ${CMAKE_CURRENT_SOURCE_DIR}/openapi.test.js)
set_tests_properties(openapi_document PROPERTIES
  ENVIRONMENT "DEFORMD_BINARY=$<TARGET_FILE:deformd>"
  TIMEOUT 120)
