# The deformd binary: offline tool (info, apply), the server (serve) and the load tool (load).

# The command-line parser, shared with the subcommands built as libraries (deformd::load).
add_library(deformd_app_arguments STATIC arguments.cpp)
add_library(deformd::app_arguments ALIAS deformd_app_arguments)
target_include_directories(deformd_app_arguments PUBLIC ${CMAKE_SOURCE_DIR})

add_executable(deformd
  main.cpp
  cli_model.cpp
  info_command.cpp
  apply_command.cpp
)
target_compile_definitions(deformd PRIVATE DEFORMD_VERSION="${PROJECT_VERSION}")
target_link_libraries(deformd PRIVATE deformd::core deformd::protocol deformd::server
  deformd::load deformd::app_arguments)
