cmake_minimum_required(VERSION 3.22)
project(deformd VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(DEFORMD_BUILD_TESTS "Build the tests" ON)
option(DEFORMD_BUILD_BENCHMARKS "Build the benchmark programs" ON)
option(DEFORMD_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(DEFORMD_FUZZ "Build the libFuzzer targets in fuzz/ (clang; turns DEFORMD_SANITIZE on)" OFF)
if(DEFORMD_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "DEFORMD_FUZZ needs clang++ (libFuzzer): -DCMAKE_CXX_COMPILER=clang++")
  endif()
  set(DEFORMD_SANITIZE ON)
endif()

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
endif()

add_compile_options(-Wall -Wextra)
if(DEFORMD_SANITIZE)
  # All of -fsanitize=undefined but vptr: its runtime reads memory through a pipe, so in a process
  # out of file descriptors (tests/server exhausts the server's on purpose) every dynamic type
  # looks invalid.
  add_compile_options(-fsanitize=address,undefined -fno-sanitize=vptr -fno-omit-frame-pointer
                      -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(Threads REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(OpenMesh REQUIRED)
find_package(CGAL 5.5 REQUIRED)
find_package(flann REQUIRED)
find_package(TBB REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(Boost 1.74 REQUIRED COMPONENTS system)
find_package(OpenSSL 3 REQUIRED)
find_package(ZLIB REQUIRED)
find_package(TinyGLTF 2.7 REQUIRED)
find_package(meshoptimizer 0.18 REQUIRED)

# Test data: the Stanford bunny from the npm package `bunny` (fetched by scripts/setup.sh),
# converted to OFF at build time.
set(DEFORMD_TESTDATA_DIR ${CMAKE_BINARY_DIR}/testdata)
set(DEFORMD_BUNNY_PACKAGE ${CMAKE_SOURCE_DIR}/tools/testdata/node_modules/bunny)
find_program(NODE_PROGRAM node REQUIRED)
add_custom_command(
  OUTPUT ${DEFORMD_TESTDATA_DIR}/bunny.off
  COMMAND ${CMAKE_COMMAND} -E make_directory ${DEFORMD_TESTDATA_DIR}
  COMMAND ${NODE_PROGRAM} ${CMAKE_SOURCE_DIR}/tools/testdata/bunny_to_off.js ${DEFORMD_TESTDATA_DIR}/bunny.off
  DEPENDS ${CMAKE_SOURCE_DIR}/tools/testdata/bunny_to_off.js
  COMMENT "Converting the Stanford bunny (npm package bunny) to OFF")
add_custom_target(deformd_testdata ALL DEPENDS ${DEFORMD_TESTDATA_DIR}/bunny.off)

add_subdirectory(core)
add_subdirectory(protocol)
add_subdirectory(server)
add_subdirectory(load)
add_subdirectory(app)
if(DEFORMD_FUZZ)
  # libFuzzer's coverage in the libraries; the fuzz targets add it to themselves (fuzz/).
  foreach(library deformd_core_cgal deformd_core deformd_protocol deformd_server)
    target_compile_options(${library} PRIVATE -fsanitize=fuzzer-no-link)
  endforeach()
endif()

if(DEFORMD_BUILD_BENCHMARKS)
  add_subdirectory(bench)
endif()
if(DEFORMD_BUILD_TESTS OR DEFORMD_FUZZ)
  enable_testing()
endif()
if(DEFORMD_BUILD_TESTS)
  add_subdirectory(tests)
endif()
if(DEFORMD_SANITIZE AND DEFORMD_BUILD_TESTS)
  # The server's integration tests (those of tests/server that do not link deformd::server) are
  # clients of `deformd serve` in another process, which is what the sanitizers check there:
  # their own Beast client code is built without them, at half the compile time.
  get_property(server_tests DIRECTORY tests/server PROPERTY BUILDSYSTEM_TARGETS)
  foreach(test IN LISTS server_tests)
    get_target_property(libraries ${test} LINK_LIBRARIES)
    if(NOT "deformd::server" IN_LIST libraries)
      target_compile_options(${test} PRIVATE -fno-sanitize=all)
    endif()
  endforeach()
endif()
if(DEFORMD_FUZZ)
  add_subdirectory(fuzz)
endif()
