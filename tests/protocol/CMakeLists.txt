deformd_add_test(test_protocol_command_json command_json_test.cpp LIBS deformd::protocol)
deformd_add_test(test_protocol_frames frames_test.cpp LIBS deformd::protocol)
deformd_add_test(test_protocol_weight_column weight_column_test.cpp LIBS deformd::protocol)
deformd_add_test(test_protocol_messages messages_test.cpp LIBS deformd::protocol)
deformd_add_test(test_protocol_model_options model_options_test.cpp LIBS deformd::protocol)
deformd_add_test(test_protocol_server_messages server_messages_test.cpp LIBS deformd::protocol)
deformd_add_test(test_protocol_wire_json wire_json_test.cpp LIBS deformd::protocol)
deformd_add_test(test_protocol_number_text number_text_test.cpp LIBS deformd::protocol)
deformd_add_test(test_protocol_wire_form wire_form_test.cpp LIBS deformd::protocol)
deformd_add_test(test_protocol_client_message client_message_test.cpp LIBS deformd::protocol)
deformd_add_test(test_protocol_log_record log_record_test.cpp LIBS deformd::protocol)
deformd_add_test(test_protocol_glb glb_test.cpp LIBS deformd::protocol TinyGLTF::TinyGLTF)

# protocol_schema: the JSON Schemas of the WebSocket messages (protocol/schema/*.schema.json)
# against PROTOCOL.md's examples, protocol/schema/examples.json and the request literals of the
# C++ tests, with a real `deformd serve` as the parser's verdict (tests/protocol/schema.test.js;
# ajv from web_client/node_modules: `npm ci` in web_client/, scripts/setup.sh). One server and a
# few hundred messages: cheap, so also in the sanitized build.
find_program(DEFORMD_NODE node)
if(NOT DEFORMD_NODE)
  message(FATAL_ERROR "the protocol schema test needs node: run scripts/setup.sh")
endif()
# Node 20 has a global WebSocket behind this flag.
add_test(NAME protocol_schema
  COMMAND ${DEFORMD_NODE} --experimental-websocket --test ${CMAKE_CURRENT_SOURCE_DIR}/schema.test.js
  WORKING_DIRECTORY ${CMAKE_SOURCE_DIR})
set_tests_properties(protocol_schema PROPERTIES
  ENVIRONMENT "DEFORMD_BINARY=$<TARGET_FILE:deformd>;DEFORMD_RECORDED_REQUESTS=${DEFORMD_RECORDED_REQUESTS}"
  FIXTURES_REQUIRED recorded_requests
  TIMEOUT 900)
