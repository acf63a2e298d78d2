#include "core/model.hpp"

#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "core/editor.hpp"

#include "core/generate.hpp"
#include "test_meshes.hpp"

namespace deformd {
namespace {

void check_model(Mesh mesh) {
  const std::size_t vertices = mesh.vertex_count();
  mesh.normals.clear();  // precompute_model computes them
  const auto started = std::chrono::steady_clock::now();
  const DeformationModel model = precompute_model(std::move(mesh));
  const double elapsed_ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - started).count();
  EXPECT_EQ(model.mesh.vertex_count(), vertices);
  EXPECT_EQ(model.mesh.normals.size(), 3 * vertices);
  EXPECT_EQ(model.weights.vertex_count, vertices);
  EXPECT_EQ(model.weights.point_count, model.points.size());
  EXPECT_GE(model.timings.voronoi_vertices, model.timings.inside_vertices);
  EXPECT_GT(model.timings.inside_vertices, 0u);
  EXPECT_GT(model.timings.voronoi_ms, 0.0);
  EXPECT_GT(model.timings.weights_ms, 0.0);
  // The stages run one after another within the call: their times add up to no more than it.
  EXPECT_LE(model.timings.total_ms(), elapsed_ms);

  // Partition of unity, and how many local (non-master) points a vertex has.
  const std::size_t master = model.points.size() - 1;
  std::size_t local_entries = 0;
  for (std::size_t i = 0; i < vertices; ++i) {
    double sum = 0;
    for (std::uint32_t k = model.weights.row_offsets[i]; k < model.weights.row_offsets[i + 1];
         ++k) {
      sum += model.weights.row_weights[k];
      local_entries += model.weights.row_points[k] != master;
    }
    EXPECT_NEAR(sum, 1.0, 1e-6);
  }
  // The defaults give every vertex a few local points on average (locality with overlap).
  const double per_vertex = static_cast<double>(local_entries) / static_cast<double>(vertices);
  EXPECT_GT(per_vertex, 3.0);
  EXPECT_LT(per_vertex, 20.0);
}

TEST(Model, PrecomputesTheBunny) {
  check_model(test::bunny());
}

TEST(Model, PrecomputesGeneratedMeshes) {
  check_model(make_sphere({.radius = 1.0, .subdivisions = 4}));
  check_model(make_square_pillar({}));
  check_model(make_torus({}));
}

TEST(Model, RejectsAnEmptyMesh) {
  EXPECT_THROW(precompute_model(Mesh{}), std::invalid_argument);
  ModelOptions bad;
  bad.weights.sigma_factor = -1;
  EXPECT_THROW(precompute_model(make_sphere({}), bad), std::invalid_argument);
}

/// The estimate a server budgets with covers what a precompute really makes and holds.
TEST(PrecomputeEstimate, CoversTheModelOnGeneratedAndScannedMeshes) {
  for (const auto& [name, mesh] :
       {std::pair{"bunny", test::bunny()}, std::pair{"pillar", make_square_pillar()},
        std::pair{"sphere", make_sphere({})}}) {
    for (const double radius_factor : {1.0, 1.5, 3.0}) {
      SCOPED_TRACE(std::string(name) + " radius factor " + std::to_string(radius_factor));
      ModelOptions options;
      options.control_points.radius_factor = radius_factor;
      const PrecomputeEstimate e =
          estimate_precompute(mesh.vertex_count(), mesh.face_count(), options);
      const DeformationModel model = precompute_model(mesh, options, e.weights);
      EXPECT_LE(model.points.size(), e.control_points);
      EXPECT_LE(model.weights.nnz(), e.weights);
      const MeshEditor editor(model);
      EXPECT_LE(editor.memory_bytes(), e.model_bytes);
      // The precompute ends holding the mesh and the weights at once: the peak covers them.
      const std::size_t mesh_bytes =
          (model.mesh.positions.size() + model.mesh.normals.size()) * sizeof(float) +
          model.mesh.triangles.size() * sizeof(std::uint32_t);
      EXPECT_GE(e.peak_bytes, mesh_bytes + model.weights.bytes());
    }
  }
  // Counts above the vertex count count as the vertex count; the weights grow with the factor.
  ModelOptions huge;
  huge.control_points.inner_count = huge.control_points.outer_count = 10'000'000;
  huge.control_points.radius_factor = 10;
  const PrecomputeEstimate big = estimate_precompute(2900, 5800, huge);
  EXPECT_EQ(big.control_points, 2 * 2900 + 1);
  // 1 + min(local points, 16 (10 / 1.5)^3) per vertex.
  EXPECT_EQ(big.weights,
            2900u * (1 + static_cast<std::size_t>(std::ceil(16 * std::pow(10 / 1.5, 3)))));
  EXPECT_GT(big.peak_bytes, std::size_t{256} << 20);
  const PrecomputeEstimate normal = estimate_precompute(2900, 5800, ModelOptions{});
  EXPECT_LT(normal.peak_bytes, std::size_t{16} << 20);
  EXPECT_EQ(estimate_precompute(SIZE_MAX / 2, SIZE_MAX / 2, huge).peak_bytes, SIZE_MAX);
}

TEST(PrecomputeEstimate, InnerCountsAboveTheVertexCountAreBounded) {
  ModelOptions options;
  options.control_points.inner_count = 10'000'000;
  const Mesh mesh = make_square_pillar();
  const DeformationModel model = precompute_model(mesh, options);
  EXPECT_LE(model.points.count(ControlPointKind::inner), mesh.vertex_count());
}

/// One call of PrecomputeControl::progress.
struct ProgressCall {
  PrecomputeStage stage;
  double fraction;
};

/// A progress callback that records its calls and notices two at once.
struct ProgressLog {
  std::vector<ProgressCall> calls;
  std::vector<std::thread::id> threads;
  std::atomic<int> running{0};
  std::atomic<int> overlaps{0};

  PrecomputeControl control(std::size_t refuse_at = SIZE_MAX) {
    PrecomputeControl c;
    c.progress = [this, refuse_at](PrecomputeStage stage, double fraction) {
      if (running.fetch_add(1) != 0) ++overlaps;
      calls.push_back({stage, fraction});
      threads.push_back(std::this_thread::get_id());
      std::this_thread::yield();  // widen the window for an overlapping call
      const bool go_on = calls.size() <= refuse_at;
      running.fetch_sub(1);
      return go_on;
    };
    return c;
  }
};

/// A mesh whose precompute takes long enough (~0.3-1 s) for reports between a stage's ends.
Mesh larger_mesh() {
  return make_sphere({.radius = 1.0, .subdivisions = 6});
}

/// The stages in the order of their calls, checking that each one's fractions lie in [0, 1],
/// do not decrease, and begin with 0 and end with 1.
std::vector<PrecomputeStage> check_calls(const std::vector<ProgressCall>& calls) {
  std::vector<PrecomputeStage> stages;
  for (std::size_t k = 0; k < calls.size(); ++k) {
    const ProgressCall& c = calls[k];
    SCOPED_TRACE("call " + std::to_string(k) + ": " + stage_name(c.stage) + " " +
                 std::to_string(c.fraction));
    EXPECT_GE(c.fraction, 0.0);
    EXPECT_LE(c.fraction, 1.0);
    const bool first_of_stage = k == 0 || calls[k - 1].stage != c.stage;
    if (first_of_stage) {
      stages.push_back(c.stage);
      EXPECT_EQ(c.fraction, 0.0);
      if (k > 0) {
        EXPECT_EQ(calls[k - 1].fraction, 1.0);
      }
    } else {
      EXPECT_GE(c.fraction, calls[k - 1].fraction);
    }
  }
  if (!calls.empty()) {
    EXPECT_EQ(calls.back().fraction, 1.0);
  }
  return stages;
}

void expect_same_model(const DeformationModel& a, const DeformationModel& b) {
  EXPECT_EQ(a.points.positions, b.points.positions);
  EXPECT_EQ(a.points.radii, b.points.radii);
  EXPECT_EQ(a.points.kinds, b.points.kinds);
  EXPECT_EQ(a.weights.vertex_count, b.weights.vertex_count);
  EXPECT_EQ(a.weights.point_count, b.weights.point_count);
  EXPECT_EQ(a.weights.row_offsets, b.weights.row_offsets);
  EXPECT_EQ(a.weights.row_points, b.weights.row_points);
  EXPECT_EQ(a.weights.row_weights, b.weights.row_weights);
  EXPECT_EQ(a.weights.column_offsets, b.weights.column_offsets);
  EXPECT_EQ(a.weights.column_vertices, b.weights.column_vertices);
  EXPECT_EQ(a.weights.column_weights, b.weights.column_weights);
}

using Stages = std::vector<PrecomputeStage>;
const Stages all_stages = {PrecomputeStage::voronoi, PrecomputeStage::inside,
                           PrecomputeStage::prune, PrecomputeStage::weights};

TEST(PrecomputeControl, NamesTheStages) {
  EXPECT_STREQ(stage_name(PrecomputeStage::voronoi), "voronoi");
  EXPECT_STREQ(stage_name(PrecomputeStage::inside), "inside");
  EXPECT_STREQ(stage_name(PrecomputeStage::prune), "prune");
  EXPECT_STREQ(stage_name(PrecomputeStage::weights), "weights");
}

TEST(PrecomputeControl, ReportsEveryStageInOrderOneCallAtATime) {
  ModelOptions sequential;
  sequential.control_points.parallel = false;
  ModelOptions parallel_delaunay;
  parallel_delaunay.control_points.parallel_delaunay = true;
  for (const auto& [name, options] :
       {std::pair{"default", ModelOptions{}}, std::pair{"sequential", sequential},
        std::pair{"parallel Delaunay", parallel_delaunay}}) {
    SCOPED_TRACE(name);
    ProgressLog log;
    precompute_model(larger_mesh(), options, 0, log.control());
    EXPECT_EQ(check_calls(log.calls), all_stages);
    EXPECT_EQ(log.overlaps, 0);
    // Reports between the ends of the long stages, not only their 0 and 1.
    EXPECT_GT(log.calls.size(), 2 * all_stages.size());
  }
  // The bunny, small enough for no report but at the ends.
  ProgressLog log;
  precompute_model(test::bunny(), {}, 0, log.control());
  EXPECT_EQ(check_calls(log.calls), all_stages);
  EXPECT_EQ(log.overlaps, 0);
}

TEST(PrecomputeControl, ReportsOnlyTheStagesThatRun) {
  ModelOptions outer_only;
  outer_only.control_points.inner_count = 0;
  ProgressLog log;
  precompute_model(test::bunny(), outer_only, 0, log.control());
  EXPECT_EQ(check_calls(log.calls), (Stages{PrecomputeStage::prune, PrecomputeStage::weights}));

  // Invalid input: no report at all.
  ProgressLog none;
  EXPECT_THROW(precompute_model(Mesh{}, {}, 0, none.control()), std::invalid_argument);
  EXPECT_TRUE(none.calls.empty());
}

TEST(PrecomputeControl, GivesTheSameModelAsWithout) {
  ModelOptions parallel_delaunay;
  parallel_delaunay.control_points.parallel_delaunay = true;
  for (const auto& [name, mesh] :
       {std::pair{"bunny", test::bunny()}, std::pair{"torus", make_torus()},
        std::pair{"pillar", make_square_pillar({.across = 12, .along = 48})},
        std::pair{"sphere", larger_mesh()}}) {
    for (const ModelOptions& options : {ModelOptions{}, parallel_delaunay}) {
      SCOPED_TRACE(std::string(name) +
                   (options.control_points.parallel_delaunay ? ", parallel Delaunay" : ""));
      const DeformationModel without = precompute_model(mesh, options);
      ProgressLog log;
      const DeformationModel with = precompute_model(mesh, options, 0, log.control());
      expect_same_model(without, with);
      EXPECT_FALSE(log.calls.empty());
    }
  }
}

TEST(PrecomputeControl, CancelsAtTheFirstCallOfEachStage) {
  const Mesh mesh = larger_mesh();
  for (const PrecomputeStage stage : all_stages) {
    SCOPED_TRACE(stage_name(stage));
    std::vector<ProgressCall> calls;
    PrecomputeControl control;
    control.progress = [&](PrecomputeStage s, double fraction) {
      calls.push_back({s, fraction});
      return s != stage;
    };
    EXPECT_THROW(precompute_model(mesh, {}, 0, control), PrecomputeCancelled);
    // The refusal was the last call: the first one of that stage.
    ASSERT_FALSE(calls.empty());
    EXPECT_EQ(calls.back().stage, stage);
    EXPECT_EQ(calls.back().fraction, 0.0);
    EXPECT_EQ(std::count_if(calls.begin(), calls.end(),
                            [&](const ProgressCall& c) { return c.stage == stage; }),
              1);
  }
}

TEST(PrecomputeControl, CancelsAfterAnyNumberOfCalls) {
  const Mesh mesh = larger_mesh();
  ProgressLog full;
  precompute_model(mesh, {}, 0, full.control());
  const std::size_t total = full.calls.size();
  ASSERT_GT(total, 8u);
  // Every run makes at least the 8 calls at the stages' ends; the others depend on the timing.
  for (const std::size_t n :
       {std::size_t{0}, std::size_t{1}, std::size_t{4}, std::size_t{7}, total / 3, total / 2}) {
    SCOPED_TRACE("refused after " + std::to_string(n) + " of " + std::to_string(total) + " calls");
    ProgressLog log;
    bool cancelled = false;
    try {
      precompute_model(mesh, {}, 0, log.control(n));
    } catch (const PrecomputeCancelled&) {
      cancelled = true;
    }
    if (n < 8) {
      EXPECT_TRUE(cancelled);
    }
    if (cancelled) {
      EXPECT_EQ(log.calls.size(), n + 1);  // no call after the refusal
    } else {
      EXPECT_LE(log.calls.size(), n);  // a faster run, with fewer calls
    }
    EXPECT_EQ(log.overlaps, 0);
  }
}

TEST(PrecomputeControl, RunsWithinTheCallersArena) {
  const Mesh mesh = larger_mesh();
  const DeformationModel outside = precompute_model(mesh);
  ModelOptions parallel_delaunay;
  parallel_delaunay.control_points.parallel_delaunay = true;
  for (const auto& run :
       {std::pair{1, ModelOptions{}}, std::pair{2, ModelOptions{}}, std::pair{1, parallel_delaunay},
        std::pair{2, parallel_delaunay}}) {
    // Plain names, not a structured binding: C++17 lambdas cannot capture those.
    const int concurrency = run.first;
    const ModelOptions& options = run.second;
    SCOPED_TRACE("arena of " + std::to_string(concurrency) +
                 (options.control_points.parallel_delaunay ? ", parallel Delaunay" : ""));
    ProgressLog log;
    std::vector<int> concurrency_seen;
    PrecomputeControl control = log.control();
    PrecomputeControl watching;
    watching.progress = [&](PrecomputeStage stage, double fraction) {
      concurrency_seen.push_back(tbb::this_task_arena::max_concurrency());
      return control.progress(stage, fraction);
    };
    std::thread::id caller;
    tbb::task_arena arena(concurrency);
    const DeformationModel inside = arena.execute([&] {
      caller = std::this_thread::get_id();
      return precompute_model(mesh, options, 0, watching);
    });
    expect_same_model(outside, inside);
    EXPECT_EQ(check_calls(log.calls), all_stages);
    for (const int seen : concurrency_seen) EXPECT_LE(seen, concurrency);
    if (concurrency == 1) {
      // No other thread ran any of it (reports come from the threads doing the work).
      for (const std::thread::id id : log.threads) EXPECT_EQ(id, caller);
    }
  }
  // The same without the control, in an arena of one.
  tbb::task_arena one(1);
  expect_same_model(outside, one.execute([&] { return precompute_model(mesh); }));
}

}  // namespace
}  // namespace deformd
