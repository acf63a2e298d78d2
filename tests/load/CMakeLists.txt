# `deformd load`: unit tests of its pieces, and a smoke test against a real `deformd serve`.
deformd_add_test(test_load_units
  load_options_test.cpp
  stats_test.cpp
  ply_reader_test.cpp
  replica_test.cpp
  LIBS deformd::load deformd::core)

# One ctest test named test_load_smoke (the whole program): it starts servers and runs the tool.
add_executable(test_load_smoke smoke_test.cpp)
target_link_libraries(test_load_smoke PRIVATE deformd_test_server_harness GTest::gtest_main)
target_include_directories(test_load_smoke PRIVATE ${CMAKE_SOURCE_DIR}/tests)
target_compile_definitions(test_load_smoke PRIVATE
  DEFORMD_TESTDATA_DIR="${DEFORMD_TESTDATA_DIR}"
  DEFORMD_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
  DEFORMD_BINARY="$<TARGET_FILE:deformd>")
add_dependencies(test_load_smoke deformd_testdata deformd)
add_test(NAME test_load_smoke COMMAND test_load_smoke)
set_tests_properties(test_load_smoke PROPERTIES TIMEOUT 300)
