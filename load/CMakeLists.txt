# deformd::load: `deformd load`, headless WebSocket clients that edit served meshes at a fixed
# rate, time the commands and check the clients' copies against the server's.
add_library(deformd_load STATIC
  consistency.cpp
  edit_script.cpp
  http_client.cpp
  load_client.cpp
  load_command.cpp
  load_options.cpp
  ply_reader.cpp
  report.cpp
  stats.cpp
)
add_library(deformd::load ALIAS deformd_load)
target_include_directories(deformd_load PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(deformd_load PUBLIC deformd::protocol deformd::app_arguments Boost::system
  nlohmann_json::nlohmann_json Threads::Threads)
# The same Beast as the server's in the one deformd binary.
target_compile_definitions(deformd_load PUBLIC BOOST_BEAST_USE_STD_STRING_VIEW)
