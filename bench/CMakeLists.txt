# Benchmark programs: each prints its figures (see docs/BENCHMARKS.md for the commands).

add_executable(bench_deform bench_deform.cpp)
target_link_libraries(bench_deform PRIVATE deformd::core)

add_executable(bench_precompute bench_precompute.cpp)
target_link_libraries(bench_precompute PRIVATE deformd::core CGAL::CGAL)
target_compile_definitions(bench_precompute PRIVATE DEFORMD_TESTDATA_DIR="${DEFORMD_TESTDATA_DIR}")
add_dependencies(bench_precompute deformd_testdata)

add_executable(bench_twist bench_twist.cpp)
target_link_libraries(bench_twist PRIVATE deformd::core TBB::tbb)
# Shares the bunny-ear axis with the twist tests.
target_include_directories(bench_twist PRIVATE ${CMAKE_SOURCE_DIR}/tests)
target_compile_definitions(bench_twist PRIVATE DEFORMD_TESTDATA_DIR="${DEFORMD_TESTDATA_DIR}"
                                               DEFORMD_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
add_dependencies(bench_twist deformd_testdata)

add_executable(bench_editor bench_editor.cpp)
target_link_libraries(bench_editor PRIVATE deformd::core)
target_compile_definitions(bench_editor PRIVATE DEFORMD_TESTDATA_DIR="${DEFORMD_TESTDATA_DIR}")
add_dependencies(bench_editor deformd_testdata)

add_executable(make_scan_mesh make_scan_mesh.cpp)
target_link_libraries(make_scan_mesh PRIVATE deformd::core)

add_executable(bench_mesh_io bench_mesh_io.cpp)
target_link_libraries(bench_mesh_io PRIVATE deformd::core)

add_executable(bench_inside bench_inside.cpp)
target_link_libraries(bench_inside PRIVATE deformd::core TBB::tbb)
target_compile_definitions(bench_inside PRIVATE DEFORMD_TESTDATA_DIR="${DEFORMD_TESTDATA_DIR}")
add_dependencies(bench_inside deformd_testdata)

add_executable(bench_frames bench_frames.cpp)
target_link_libraries(bench_frames PRIVATE deformd::core deformd::protocol TBB::tbb)
