# The deformd binary: offline tool (info, apply) and, later, the server (serve).
add_executable(deformd
  main.cpp
)
target_link_libraries(deformd PRIVATE deformd::core deformd::protocol)
