# deformd::core: geometry only. OpenMesh, CGAL and FLANN are private to its .cpp files.
add_library(deformd_core STATIC
  mesh.cpp
  mesh_io.cpp
  generate.cpp
  voronoi.cpp
  inside_test.cpp
  octree_prune.cpp
  control_points.cpp
  weights.cpp
  deform.cpp
  twist.cpp
  mesh_metrics.cpp
  model.cpp
  editor.cpp
)
add_library(deformd::core ALIAS deformd_core)
target_include_directories(deformd_core PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(deformd_core
  PUBLIC Threads::Threads
  PRIVATE OpenMeshCore CGAL::CGAL flann::flann_cpp TBB::tbb TBB::tbbmalloc Eigen3::Eigen)
