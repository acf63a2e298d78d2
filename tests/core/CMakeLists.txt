deformd_add_test(test_core_mesh mesh_test.cpp LIBS deformd::core)
deformd_add_test(test_core_generate generate_test.cpp LIBS deformd::core)
deformd_add_test(test_core_mesh_io mesh_io_test.cpp LIBS deformd::core)
deformd_add_test(test_core_voronoi voronoi_test.cpp LIBS deformd::core)
deformd_add_test(test_core_inside_test inside_test_test.cpp LIBS deformd::core)
deformd_add_test(test_core_octree_prune octree_prune_test.cpp LIBS deformd::core)
deformd_add_test(test_core_control_points control_points_test.cpp LIBS deformd::core)
deformd_add_test(test_core_weights weights_test.cpp LIBS deformd::core)
deformd_add_test(test_core_deform deform_test.cpp LIBS deformd::core)
deformd_add_test(test_core_twist twist_test.cpp LIBS deformd::core)
deformd_add_test(test_core_mesh_metrics mesh_metrics_test.cpp LIBS deformd::core)
deformd_add_test(test_core_model model_test.cpp LIBS deformd::core)
deformd_add_test(test_core_editor editor_test.cpp LIBS deformd::core)
deformd_add_test(test_core_model_cache model_cache_test.cpp LIBS deformd::core)

# The deformation tests once more on the portable loops: the AVX2 ones run where the CPU has them.
gtest_discover_tests(test_core_deform TEST_PREFIX "portable/" DISCOVERY_TIMEOUT 60
                     PROPERTIES TIMEOUT 600 ENVIRONMENT DEFORMD_SIMD=portable)
