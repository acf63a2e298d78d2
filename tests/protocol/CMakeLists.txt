deformd_add_test(test_protocol_command_json command_json_test.cpp LIBS deformd::protocol)
deformd_add_test(test_protocol_frames frames_test.cpp LIBS deformd::protocol)
deformd_add_test(test_protocol_messages messages_test.cpp LIBS deformd::protocol)
