// Runs the built deformd binary as a user would and checks what it prints and writes.

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include <nlohmann/json.hpp>

#include "test_meshes.hpp"

namespace deformd {
namespace {

namespace fs = std::filesystem;

struct RunResult {
  int exit_code = -1;
  std::string out;
  std::string err;
};

std::string read_text(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

void write_text(const fs::path& path, const std::string& text) {
  std::ofstream(path, std::ios::binary) << text;
}

std::string quoted(const std::string& arg) {
  std::string result = "'";
  for (const char c : arg) result += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return result + "'";
}

/// A temporary directory per test, removed afterwards.
class CliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::temp_directory_path() /
           ("deformd_cli_" + std::string(info->name()) + "_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  fs::path path(const std::string& name) const { return dir_ / name; }

  /// Runs `deformd ARGS...` with stdout and stderr captured.
  RunResult run(const std::vector<std::string>& args) const {
    std::string command = quoted(DEFORMD_BINARY);
    for (const std::string& arg : args) command.append(" ").append(quoted(arg));
    command.append(" >").append(quoted(path("stdout").string()));
    command.append(" 2>").append(quoted(path("stderr").string()));
    const int status = std::system(command.c_str());
    RunResult result;
    result.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    result.out = read_text(path("stdout"));
    result.err = read_text(path("stderr"));
    return result;
  }

  nlohmann::json info_json(const std::vector<std::string>& options) const {
    std::vector<std::string> args{"info", test::testdata_path("bunny.off"), "--json",
                                  "--list-control-points"};
    args.insert(args.end(), options.begin(), options.end());
    const RunResult result = run(args);
    EXPECT_EQ(result.exit_code, 0) << result.err;
    return nlohmann::json::parse(result.out);
  }

  fs::path dir_;
};

std::string bunny_path() {
  return test::testdata_path("bunny.off");
}

TEST_F(CliTest, InfoJsonShapeAndCounts) {
  const Mesh bunny = test::bunny();
  const nlohmann::json info = info_json({"--inner", "16", "--outer=24"});
  EXPECT_EQ(info.at("vertices"), bunny.vertex_count());
  EXPECT_EQ(info.at("faces"), bunny.face_count());
  const auto& counts = info.at("control_points");
  const std::size_t inner = counts.at("inner"), outer = counts.at("outer");
  EXPECT_GT(inner, 0u);
  EXPECT_LE(inner, 16u);
  EXPECT_GT(outer, 0u);
  EXPECT_LE(outer, 24u);
  EXPECT_EQ(counts.at("master"), 1);
  EXPECT_GE(info.at("weights_nnz").get<std::size_t>(), bunny.vertex_count())
      << "every vertex has at least one weight";
  for (const char* stage : {"load", "voronoi", "inside", "prune", "weights"}) {
    EXPECT_GE(info.at("timings_ms").at(stage).get<double>(), 0) << stage;
  }
  EXPECT_TRUE(info.at("read_report").contains("degenerate_faces_removed"));
  EXPECT_TRUE(info.at("read_report").contains("unreferenced_vertices"));

  const auto& list = info.at("control_point_list");
  ASSERT_EQ(list.size(), inner + outer + 1);
  for (std::size_t j = 0; j < list.size(); ++j) {
    EXPECT_EQ(list[j].at("id"), j);
    const std::string kind = list[j].at("kind");
    EXPECT_EQ(kind, j < inner ? "inner" : j < inner + outer ? "outer" : "master") << j;
    EXPECT_EQ(list[j].at("position").size(), 3u);
    EXPECT_GT(list[j].at("radius").get<double>(), 0);
  }

  const RunResult plain = run({"info", bunny_path(), "--json", "--inner", "16", "--outer", "24"});
  ASSERT_EQ(plain.exit_code, 0) << plain.err;
  const nlohmann::json without_list = nlohmann::json::parse(plain.out);
  EXPECT_FALSE(without_list.contains("control_point_list"));
  EXPECT_EQ(without_list.at("control_points"), counts) << "the same options, the same points";
}

TEST_F(CliTest, InfoSummaryForPeople) {
  const RunResult result = run({"info", bunny_path(), "--inner", "8", "--outer", "8"});
  ASSERT_EQ(result.exit_code, 0) << result.err;
  EXPECT_NE(result.out.find("1839 vertices"), std::string::npos) << result.out;
  EXPECT_NE(result.out.find("degenerate faces removed"), std::string::npos) << result.out;
  EXPECT_NE(result.out.find("unreferenced vertices"), std::string::npos) << result.out;
  EXPECT_EQ(result.out.find("{"), std::string::npos) << "no JSON without --json";
}

TEST_F(CliTest, ApplyResetOnlyReproducesTheInput) {
  write_text(path("reset.jsonl"), "\n{\"op\":\"reset\"}\n   \n");
  const Mesh bunny = test::bunny();
  for (const char* name : {"out.off", "out.obj", "out.ply"}) {
    const RunResult result = run({"apply", bunny_path(), "--commands", path("reset.jsonl").string(),
                                  "--out", path(name).string()});
    ASSERT_EQ(result.exit_code, 0) << name << ": " << result.err;
    const Mesh out = read_mesh(path(name).string());
    EXPECT_EQ(out.positions, bunny.positions) << name << ": float positions must round-trip";
    EXPECT_EQ(out.triangles, bunny.triangles) << name;
  }
}

TEST_F(CliTest, TranslatingEveryControlPointTranslatesTheMesh) {
  const nlohmann::json info = info_json({"--inner", "16", "--outer", "24"});
  nlohmann::json move = {{"op", "move"}, {"points", nlohmann::json::array()}};
  for (const auto& point : info.at("control_point_list")) {
    move["points"].push_back({{"id", point.at("id")}, {"by", {0.25, -0.5, 1.0}}});
  }
  write_text(path("move.jsonl"), move.dump() + "\n");
  const RunResult result =
      run({"apply", bunny_path(), "--inner", "16", "--outer", "24", "--commands",
           path("move.jsonl").string(), "--out", path("moved.off").string()});
  ASSERT_EQ(result.exit_code, 0) << result.err;
  const Mesh bunny = test::bunny();
  const Mesh moved = read_mesh(path("moved.off").string());
  ASSERT_EQ(moved.positions.size(), bunny.positions.size());
  const double by[3] = {0.25, -0.5, 1.0};
  for (std::size_t i = 0; i < bunny.positions.size(); ++i) {
    ASSERT_NEAR(moved.positions[i], bunny.positions[i] + by[i % 3], 1e-4) << i;
  }
}

// `deformd apply` reads a rotate of several points about a pivot through the same parser: all
// the control points turned a quarter about the pivot c turn the mesh rigidly, v' = c + R (v - c)
// (rows of W sum to 1), and a scale of them all about c scales it.
TEST_F(CliTest, TurningEveryControlPointAboutAPivotTurnsTheMesh) {
  const nlohmann::json info = info_json({"--inner", "16", "--outer", "24"});
  nlohmann::json all = nlohmann::json::array();
  for (const auto& point : info.at("control_point_list")) all.push_back(point.at("id"));
  const double c[3] = {0.5, 3.0, -1.0};
  const nlohmann::json pivot = {c[0], c[1], c[2]};
  write_text(path("turn.jsonl"),
             nlohmann::json({{"op", "rotate"},
                             {"points", all},
                             {"axis", {0, 0, 2}},
                             {"angle", M_PI / 2},
                             {"pivot", pivot}})
                     .dump() +
                 "\n" +
                 nlohmann::json({{"op", "scale"}, {"points", all}, {"factor", 1.5}, {"pivot", pivot}})
                     .dump() +
                 "\n");
  const RunResult result =
      run({"apply", bunny_path(), "--inner", "16", "--outer", "24", "--commands",
           path("turn.jsonl").string(), "--out", path("turned.off").string()});
  ASSERT_EQ(result.exit_code, 0) << result.err;
  const Mesh bunny = test::bunny();
  const Mesh turned = read_mesh(path("turned.off").string());
  ASSERT_EQ(turned.positions.size(), bunny.positions.size());
  for (std::size_t v = 0; v < bunny.vertex_count(); ++v) {
    const float* p = &bunny.positions[3 * v];
    // A quarter turn about z: (x, y) - c -> (-(y - cy), x - cx), then scaled by 1.5 about c.
    const double want[3] = {c[0] - 1.5 * (p[1] - c[1]), c[1] + 1.5 * (p[0] - c[0]),
                            c[2] + 1.5 * (p[2] - c[2])};
    for (int k = 0; k < 3; ++k) {
      ASSERT_NEAR(turned.positions[3 * v + k], want[k], 1e-4) << "vertex " << v << ", " << k;
    }
  }
}

TEST_F(CliTest, BadLineIsNamedAndNothingIsWritten) {
  write_text(path("bad.jsonl"),
             "{\"op\":\"reset\"}\n{\"op\":\"move\",\"points\":[{\"id\":1,\"by\":[1,2]}]}\n");
  RunResult result = run({"apply", bunny_path(), "--commands", path("bad.jsonl").string(), "--out",
                          path("bad.off").string()});
  EXPECT_NE(result.exit_code, 0);
  EXPECT_NE(result.err.find("bad.jsonl:2: bad_argument: points[0].by"), std::string::npos)
      << result.err;
  EXPECT_FALSE(fs::exists(path("bad.off")));

  // A line that parses but does not fit the mesh is reported the same way.
  write_text(
      path("unknown.jsonl"),
      "{\"op\":\"reset\"}\n\n{\"op\":\"move\",\"points\":[{\"id\":99999,\"by\":[1,2,3]}]}\n");
  result = run({"apply", bunny_path(), "--commands", path("unknown.jsonl").string(), "--out",
                path("unknown.off").string()});
  EXPECT_NE(result.exit_code, 0);
  EXPECT_NE(result.err.find("unknown.jsonl:3: unknown_control_point"), std::string::npos)
      << result.err;
  EXPECT_FALSE(fs::exists(path("unknown.off")));

  write_text(path("undo.jsonl"), "{\"op\":\"undo\"}\n");
  result = run({"apply", bunny_path(), "--commands", path("undo.jsonl").string(), "--out",
                path("undo.off").string()});
  EXPECT_NE(result.err.find("undo.jsonl:1: nothing_to_undo"), std::string::npos) << result.err;
  EXPECT_FALSE(fs::exists(path("undo.off")));
}

/// The offline tool shares the server's defence: numbers beyond a double, nesting, bounded work.
TEST_F(CliTest, HostileLinesAreReportedNotFatal) {
  const std::pair<std::string, std::string> cases[] = {
      {"[1e400]", "1: bad_argument: [0]: number out of range"},
      {R"({"op":"move","points":[{"id":1,"by":[0,1e400,0]}]})",
       "1: bad_argument: points[0].by[1]: number out of range"},
      {std::string(100, '[') + std::string(100, ']'), "1: bad_json"},
      {R"({"op":"twist","from":[0,0,0],"to":[0,1,0],"angle":1,"region":{"mode":"paper","distance":1e-17}})",
       "1: too_large: twist: paper region"},
  };
  for (const auto& [line, expected] : cases) {
    SCOPED_TRACE(line.substr(0, 60));
    write_text(path("hostile.jsonl"), line + "\n");
    const auto started = std::chrono::steady_clock::now();
    const RunResult result = run({"apply", bunny_path(), "--commands",
                                  path("hostile.jsonl").string(), "--out",
                                  path("hostile.off").string()});
    EXPECT_EQ(result.exit_code, 1) << result.err;
    EXPECT_NE(result.err.find("hostile.jsonl:" + expected), std::string::npos) << result.err;
    EXPECT_LT(std::chrono::steady_clock::now() - started, std::chrono::seconds(20));
    EXPECT_FALSE(fs::exists(path("hostile.off")));
  }
}

TEST_F(CliTest, UsageErrorsExitTwo) {
  write_text(path("c.jsonl"), "{\"op\":\"reset\"}\n");
  const std::string commands = path("c.jsonl").string();
  const std::string out = path("o.off").string();
  for (const auto& args : std::vector<std::vector<std::string>>{
           {"info", bunny_path(), "--frobnicate"},
           {"info", bunny_path(), "--inner", "many"},
           {"info", bunny_path(), "--inner", "0", "--outer", "0"},
           {"info", bunny_path(), "--radius-factor", "-1"},
           {"info", bunny_path(), "--inside", "sometimes"},
           {"info", bunny_path(), "--falloff", "hard"},
           {"info", bunny_path(), "--sigma-factor"},
           {"info"},
           {"apply", bunny_path(), "--out", out},
           {"apply", bunny_path(), "--commands", commands},
           {"apply", bunny_path(), "--commands", commands, "--out", path("o.stl").string()},
           {"frobnicate"},
           {}}) {
    const RunResult result = run(args);
    std::string joined;
    for (const auto& arg : args) joined += arg + " ";
    EXPECT_EQ(result.exit_code, 2) << joined;
    EXPECT_FALSE(result.err.empty()) << joined;
  }
  EXPECT_FALSE(fs::exists(out));
}

TEST_F(CliTest, MissingOrBadFilesExitOneWithAMessage) {
  write_text(path("c.jsonl"), "{\"op\":\"reset\"}\n");
  write_text(path("garbage.off"), "OFF\nthis is not a mesh\n");
  const std::string out = path("o.off").string();

  RunResult result = run({"info", path("missing.off").string()});
  EXPECT_EQ(result.exit_code, 1);
  EXPECT_NE(result.err.find("missing.off"), std::string::npos) << result.err;

  result = run({"info", path("garbage.off").string()});
  EXPECT_EQ(result.exit_code, 1);
  EXPECT_NE(result.err.find("garbage.off"), std::string::npos) << result.err;

  result = run({"apply", path("garbage.off").string(), "--commands", path("c.jsonl").string(),
                "--out", out});
  EXPECT_EQ(result.exit_code, 1);
  EXPECT_NE(result.err.find("garbage.off"), std::string::npos) << result.err;

  result = run({"apply", bunny_path(), "--commands", path("missing.jsonl").string(), "--out", out});
  EXPECT_EQ(result.exit_code, 1);
  EXPECT_NE(result.err.find("missing.jsonl"), std::string::npos) << result.err;
  EXPECT_FALSE(fs::exists(out));
}

TEST_F(CliTest, HelpAndVersion) {
  RunResult result = run({"--help"});
  EXPECT_EQ(result.exit_code, 0);
  EXPECT_NE(result.out.find("info"), std::string::npos);
  EXPECT_NE(result.out.find("apply"), std::string::npos);

  for (const auto& args :
       std::vector<std::vector<std::string>>{{"help", "apply"}, {"apply", "--help"}}) {
    result = run(args);
    EXPECT_EQ(result.exit_code, 0);
    EXPECT_NE(result.out.find("--commands"), std::string::npos) << result.out;
    EXPECT_NE(result.out.find("--inner"), std::string::npos) << result.out;
  }
  result = run({"info", "--help"});
  EXPECT_EQ(result.exit_code, 0);
  EXPECT_NE(result.out.find("--list-control-points"), std::string::npos) << result.out;

  result = run({"help", "nonsense"});
  EXPECT_EQ(result.exit_code, 2);

  result = run({"--version"});
  EXPECT_EQ(result.exit_code, 0);
  EXPECT_EQ(result.out.rfind("deformd ", 0), 0u) << result.out;
}

}  // namespace
}  // namespace deformd
