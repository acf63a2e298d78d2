# deformd::core: geometry only. OpenMesh, CGAL and FLANN are private to its .cpp files.

# The two sources built on CGAL's exact predicates. CGAL's target adds -frounding-math, which
# also stops GCC from vectorising floating-point selects: keep it on these files only.
add_library(deformd_core_cgal OBJECT
  voronoi.cpp
  inside_test.cpp
)
target_include_directories(deformd_core_cgal PRIVATE ${CMAKE_SOURCE_DIR})
target_link_libraries(deformd_core_cgal PRIVATE CGAL::CGAL TBB::tbb flann::flann_cpp)

add_library(deformd_core STATIC
  mesh.cpp
  mesh_io.cpp
  generate.cpp
  octree_prune.cpp
  control_points.cpp
  weights.cpp
  deform.cpp
  twist.cpp
  mesh_metrics.cpp
  model.cpp
  editor.cpp
  model_cache.cpp
  progress.cpp
  coalesce.cpp
  id_set.cpp
)
add_library(deformd::core ALIAS deformd_core)
target_include_directories(deformd_core PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(deformd_core
  PUBLIC Threads::Threads
  PRIVATE deformd_core_cgal OpenMeshCore flann::flann_cpp TBB::tbb TBB::tbbmalloc Eigen3::Eigen)
