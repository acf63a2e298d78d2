find_package(GTest REQUIRED)
include(GoogleTest)

# deformd_add_test(NAME SOURCES... [LIBS libs...]): one GoogleTest program, its tests found by ctest.
function(deformd_add_test name)
  cmake_parse_arguments(ARG "" "" "LIBS" ${ARGN})
  add_executable(${name} ${ARG_UNPARSED_ARGUMENTS})
  target_link_libraries(${name} PRIVATE ${ARG_LIBS} GTest::gtest GTest::gtest_main)
  target_include_directories(${name} PRIVATE ${CMAKE_SOURCE_DIR}/tests)
  target_compile_definitions(${name} PRIVATE
    DEFORMD_TESTDATA_DIR="${DEFORMD_TESTDATA_DIR}"
    DEFORMD_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
    DEFORMD_BINARY="$<TARGET_FILE:deformd>")
  add_dependencies(${name} deformd_testdata deformd)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endfunction()

add_subdirectory(core)
add_subdirectory(protocol)
add_subdirectory(app)
add_subdirectory(server)
add_subdirectory(load)
add_subdirectory(e2e)
add_subdirectory(clients)
