# Integration tests: the real `deformd serve` on 127.0.0.1, driven by Beast clients.
set(DEFORMD_SERVER_TEST_LIBS deformd::core deformd::protocol Boost::system Threads::Threads)
deformd_add_test(test_server_ws ws_test.cpp LIBS ${DEFORMD_SERVER_TEST_LIBS})
deformd_add_test(test_server_http http_test.cpp LIBS ${DEFORMD_SERVER_TEST_LIBS})
deformd_add_test(test_server_bad_inputs bad_inputs_test.cpp LIBS ${DEFORMD_SERVER_TEST_LIBS})
deformd_add_test(test_server_connections connections_test.cpp LIBS ${DEFORMD_SERVER_TEST_LIBS})
deformd_add_test(test_server_hardening hardening_test.cpp LIBS ${DEFORMD_SERVER_TEST_LIBS})
deformd_add_test(test_server_access access_test.cpp LIBS ${DEFORMD_SERVER_TEST_LIBS})
deformd_add_test(test_server_tls tls_test.cpp LIBS ${DEFORMD_SERVER_TEST_LIBS} OpenSSL::SSL)
deformd_add_test(test_server_nginx nginx_test.cpp LIBS ${DEFORMD_SERVER_TEST_LIBS} OpenSSL::SSL)
deformd_add_test(test_server_durability durability_test.cpp LIBS ${DEFORMD_SERVER_TEST_LIBS})
deformd_add_test(test_server_responsiveness responsiveness_test.cpp LIBS ${DEFORMD_SERVER_TEST_LIBS})
deformd_add_test(test_server_options options_test.cpp LIBS deformd::server)
deformd_add_test(test_server_access_rules access_unit_test.cpp LIBS deformd::server)
foreach(test test_server_ws test_server_http test_server_bad_inputs test_server_connections
        test_server_hardening test_server_access test_server_tls test_server_nginx
        test_server_durability test_server_responsiveness)
  target_compile_definitions(${test} PRIVATE BOOST_BEAST_USE_STD_STRING_VIEW)
endforeach()
