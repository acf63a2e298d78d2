# deformd::protocol: commands and messages on the wire. Never throws on wire data.
add_library(deformd_protocol STATIC
  client_message.cpp
  crc32c.cpp
  command_json.cpp
  frames.cpp
  glb.cpp
  log_record.cpp
  messages.cpp
  model_options.cpp
  number_text.cpp
  server_messages.cpp
  weight_column.cpp
  wire_form.cpp
  wire_json.cpp
)
add_library(deformd::protocol ALIAS deformd_protocol)
target_include_directories(deformd_protocol PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(deformd_protocol PUBLIC deformd::core nlohmann_json::nlohmann_json Boost::headers)
target_link_libraries(deformd_protocol PRIVATE TinyGLTF::TinyGLTF meshoptimizer::meshoptimizer TBB::tbb)
