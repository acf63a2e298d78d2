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

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
endif()

add_compile_options(-Wall -Wextra)
if(DEFORMD_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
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
add_subdirectory(app)

if(DEFORMD_BUILD_BENCHMARKS)
  add_subdirectory(bench)
endif()
if(DEFORMD_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
