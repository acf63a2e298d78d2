deformd_add_test(test_app_cli cli_test.cpp LIBS deformd::protocol)
