# deformd::server: `deformd serve`, the Boost.Beast HTTP + WebSocket server.
set(DEFORMD_DEMO_BUNNY_CPP ${CMAKE_CURRENT_BINARY_DIR}/demo_bunny_off.cpp)
add_custom_command(
  OUTPUT ${DEFORMD_DEMO_BUNNY_CPP}
  COMMAND ${CMAKE_COMMAND} -DINPUT=${DEFORMD_TESTDATA_DIR}/bunny.off
          -DOUTPUT=${DEFORMD_DEMO_BUNNY_CPP} -DFUNCTION=demo_bunny_off
          -P ${CMAKE_CURRENT_SOURCE_DIR}/embed_text.cmake
  DEPENDS ${DEFORMD_TESTDATA_DIR}/bunny.off ${CMAKE_CURRENT_SOURCE_DIR}/embed_text.cmake
  COMMENT "Embedding the demo bunny")
# The OpenAPI document of the HTTP API, served at GET /api/openapi.json.
set(DEFORMD_OPENAPI_JSON ${CMAKE_SOURCE_DIR}/protocol/schema/openapi.json)
set(DEFORMD_OPENAPI_CPP ${CMAKE_CURRENT_BINARY_DIR}/openapi_json.cpp)
add_custom_command(
  OUTPUT ${DEFORMD_OPENAPI_CPP}
  COMMAND ${CMAKE_COMMAND} -DINPUT=${DEFORMD_OPENAPI_JSON}
          -DOUTPUT=${DEFORMD_OPENAPI_CPP} -DFUNCTION=openapi_json
          -P ${CMAKE_CURRENT_SOURCE_DIR}/embed_text.cmake
  DEPENDS ${DEFORMD_OPENAPI_JSON} ${CMAKE_CURRENT_SOURCE_DIR}/embed_text.cmake
  COMMENT "Embedding the OpenAPI document")

add_library(deformd_server STATIC
  access.cpp
  cluster.cpp
  context.cpp
  demo_meshes.cpp
  http_api.cpp
  http_download.cpp
  http_session.cpp
  memory_budget.cpp
  mesh_registry.cpp
  mesh_store.cpp
  metrics.cpp
  options.cpp
  pg_connection.cpp
  pg_store.cpp
  precompute_lane.cpp
  request_id.cpp
  run_command.cpp
  serve_command.cpp
  server.cpp
  storage.cpp
  watchdog.cpp
  ws_session.cpp
  ${DEFORMD_DEMO_BUNNY_CPP}
  ${DEFORMD_OPENAPI_CPP}
)
add_library(deformd::server ALIAS deformd_server)
# libpq (libpq-dev) for the shared store (pg_store.hpp).
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBPQ REQUIRED IMPORTED_TARGET libpq)
add_dependencies(deformd_server deformd_testdata)
target_include_directories(deformd_server PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(deformd_server PUBLIC deformd::protocol deformd::core Boost::system
  OpenSSL::SSL OpenSSL::Crypto Threads::Threads TBB::tbb ZLIB::ZLIB PkgConfig::LIBPQ)
target_compile_definitions(deformd_server PRIVATE
  DEFORMD_VERSION="${PROJECT_VERSION}"
  DEFORMD_DEFAULT_WEB_ROOT="${CMAKE_SOURCE_DIR}/web_client/dist")
# Beast's string_view is std::string_view for everything built against the server.
target_compile_definitions(deformd_server PUBLIC BOOST_BEAST_USE_STD_STRING_VIEW)
