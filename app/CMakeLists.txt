# The deformd binary: offline tool (info, apply) and, later, the server (serve).
add_executable(deformd
  main.cpp
  arguments.cpp
  model_options.cpp
  cli_model.cpp
  info_command.cpp
  apply_command.cpp
)
target_compile_definitions(deformd PRIVATE DEFORMD_VERSION="${PROJECT_VERSION}")
target_link_libraries(deformd PRIVATE deformd::core deformd::protocol deformd::server)
