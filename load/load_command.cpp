#include "load/load_command.hpp"

#include <unistd.h>

#include <algorithm>
#include <cstdlib>
#include <fstream>
#include <iterator>
#include <limits>
#include <memory>
#include <stdexcept>
#include <thread>
#include <vector>

#include <boost/asio/executor_work_guard.hpp>
#include <boost/asio/io_context.hpp>
#include <nlohmann/json.hpp>

#include "load/consistency.hpp"
#include "load/http_client.hpp"
#include "load/load_client.hpp"
#include "load/ply_reader.hpp"

namespace deformd::load {
namespace {

namespace net = boost::asio;
using nlohmann::json;
using namespace std::chrono_literals;

/// Threads running every client's socket.
constexpr unsigned io_threads = 2;
/// The largest --upload file read.
constexpr std::uintmax_t max_upload_file_bytes = std::uintmax_t{1} << 31;

std::chrono::milliseconds milliseconds_of(double seconds) {
  return std::chrono::milliseconds(static_cast<std::int64_t>(seconds * 1000));
}

std::string read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("--upload: cannot open " + path);
  in.seekg(0, std::ios::end);
  const std::streamoff size = in.tellg();
  if (size < 0) throw std::runtime_error("--upload: cannot read " + path);
  if (static_cast<std::uintmax_t>(size) > max_upload_file_bytes) {
    throw std::runtime_error("--upload: " + path + " is over 2 GiB");
  }
  in.seekg(0);
  std::string bytes(static_cast<std::size_t>(size), '\0');
  if (!in.read(bytes.data(), size)) throw std::runtime_error("--upload: cannot read " + path);
  return bytes;
}

/// What the run needs of a ready mesh's summary.
struct MeshInfo {
  std::string id;
  std::size_t vertices = 0;
  std::size_t control_points = 0;
};

json parse_object(const HttpAnswer& answer, const std::string& what) {
  json parsed = json::parse(answer.body, nullptr, false);
  if (!parsed.is_object()) throw std::runtime_error(what + ": the answer is not a JSON object");
  return parsed;
}

std::size_t count_field(const json& object, const char* name) {
  const auto it = object.find(name);
  return it != object.end() && it->is_number_unsigned() ? it->get<std::size_t>() : 0;
}

/// GET `target`, again for at most 5 s while the server answers 503 too_many_connections (its
/// count of a connection that just closed may lag a little behind).
HttpAnswer get_retrying(const HttpClient& http, const std::string& target,
                        std::chrono::milliseconds timeout = 60s) {
  const auto deadline = Clock::now() + 5s;
  for (;;) {
    HttpAnswer answer = http.get(target, timeout);
    if (answer.status != 503 || answer.body.find("too_many_connections") == std::string::npos ||
        Clock::now() >= deadline) {
      return answer;
    }
    std::this_thread::sleep_for(100ms);
  }
}

/// GET /api/meshes/{id}: its summary, or a runtime_error saying why not.
json mesh_summary(const HttpClient& http, const std::string& id) {
  const HttpAnswer answer = get_retrying(http, "/api/meshes/" + id);
  if (answer.status == 404) throw std::runtime_error("no mesh " + id + " on the server");
  if (answer.status != 200) {
    throw std::runtime_error("GET /api/meshes/" + id + ": " + describe_http_error(answer));
  }
  return parse_object(answer, "GET /api/meshes/" + id);
}

std::uint64_t revision_of(const json& summary, const std::string& id) {
  const auto it = summary.find("revision");
  if (it == summary.end() || !it->is_number_unsigned()) {
    throw std::runtime_error("GET /api/meshes/" + id + ": no revision in the answer");
  }
  return it->get<std::uint64_t>();
}

/// Polls each mesh until it is ready (bounded by ready_timeout_seconds), printing its state and
/// progress when they change.
std::vector<MeshInfo> wait_until_ready(const HttpClient& http, const std::vector<std::string>& ids,
                                       std::FILE* progress) {
  const auto deadline = Clock::now() + milliseconds_of(ready_timeout_seconds);
  std::vector<MeshInfo> meshes;
  for (const std::string& id : ids) {
    std::string shown;
    for (;;) {
      const json summary = mesh_summary(http, id);
      const auto state = summary.find("state");
      const std::string s =
          state != summary.end() && state->is_string() ? state->get<std::string>() : std::string();
      if (s == "ready") {
        meshes.push_back(
            {id, count_field(summary, "vertices"), count_field(summary, "control_points")});
        break;
      }
      if (s == "failed") {
        std::string why;
        const auto error = summary.find("error");
        if (error != summary.end() && error->is_object()) {
          for (const char* field : {"code", "message"}) {
            const auto it = error->find(field);
            if (it != error->end() && it->is_string()) why += " " + it->get<std::string>();
          }
        }
        if (!why.empty()) why = ":" + why;
        throw std::runtime_error("mesh " + id + " failed to precompute" + why);
      }
      std::string line = "mesh " + id + ": " + (s.empty() ? std::string("?") : s);
      const auto fraction = summary.find("progress");
      if (fraction != summary.end() && fraction->is_number()) {
        char buffer[32];
        std::snprintf(buffer, sizeof buffer, " %.0f%%", 100 * fraction->get<double>());
        line += buffer;
      }
      const auto stage = summary.find("stage");
      if (stage != summary.end() && stage->is_string())
        line += " (" + stage->get<std::string>() + ")";
      if (line != shown && progress != nullptr) {
        std::fprintf(progress, "deformd load: %s\n", line.c_str());
        std::fflush(progress);
        shown = line;
      }
      if (Clock::now() >= deadline) {
        throw std::runtime_error("mesh " + id + " not ready after " +
                                 std::to_string(static_cast<int>(ready_timeout_seconds)) + " s");
      }
      std::this_thread::sleep_for(200ms);
    }
  }
  return meshes;
}

void upload(const HttpClient& http, const LoadOptions& o, std::FILE* progress) {
  const std::string body = read_file(o.upload_file);
  for (const std::string& id : o.meshes) {
    if (progress != nullptr) {
      std::fprintf(progress, "deformd load: PUT /api/meshes/%s (%s, %zu bytes)\n", id.c_str(),
                   o.upload_file.c_str(), body.size());
      std::fflush(progress);
    }
    const HttpAnswer answer =
        http.request("PUT", "/api/meshes/" + id + "?format=" + o.upload_format, body,
                     "application/octet-stream", 300s);
    if (answer.status != 200 && answer.status != 201) {
      throw std::runtime_error("upload of " + o.upload_file + " as " + id + ": " +
                               describe_http_error(answer));
    }
  }
}

std::size_t physical_memory_bytes() {
  const long pages = sysconf(_SC_PHYS_PAGES);
  const long page = sysconf(_SC_PAGESIZE);
  return pages > 0 && page > 0 ? static_cast<std::size_t>(pages) * static_cast<std::size_t>(page)
                               : std::size_t{8} << 30;
}

/// "client 3 (mesh bunny)" or "watcher 0 (mesh bunny)": watchers counted from 0 after the
/// `clients` sending clients.
std::string client_name(const ClientResult& r, std::size_t clients) {
  return r.watcher ? "watcher " + std::to_string(r.index - clients) + " (mesh " + r.mesh + ")"
                   : "client " + std::to_string(r.index) + " (mesh " + r.mesh + ")";
}

/// Waits until `done()` or `deadline`, polling.
template <class Done>
bool wait_until(Clock::time_point deadline, Done done) {
  for (;;) {
    if (done()) return true;
    if (Clock::now() >= deadline) return false;
    std::this_thread::sleep_for(5ms);
  }
}

/// Every connection keeps a copy of its mesh and decodes frames as large: refuses (throws
/// std::runtime_error) a run that would take more than half the machine's memory.
void check_memory(const LoadOptions& o, const std::vector<MeshInfo>& meshes) {
  const std::size_t connections = o.clients + o.watchers;
  std::size_t needed = 0;
  for (std::size_t c = 0; c < connections; ++c) {
    needed += 24 * meshes[(c < o.clients ? c : c - o.clients) % meshes.size()].vertices;
  }
  if (needed > physical_memory_bytes() / 2) {
    throw std::runtime_error(std::to_string(connections) + " clients of these meshes need about " +
                             std::to_string(needed >> 20) +
                             " MiB for their copies, over half the machine's memory");
  }
}

/// Connection `c`'s settings: round-robin over the meshes (watchers from the first mesh again);
/// in mixed mode alternate rounds drag and twist.
ClientConfig client_config(const LoadOptions& o, const std::vector<MeshInfo>& meshes,
                           std::size_t c) {
  ClientConfig config;
  config.index = c;
  config.watcher = c >= o.clients;
  const std::size_t k = meshes.size();
  const std::size_t slot = config.watcher ? c - o.clients : c;
  const MeshInfo& mesh = meshes[slot % k];
  config.mesh = mesh.id;
  const bool drag = o.mode == LoadMode::drag || (o.mode == LoadMode::mixed && (slot / k) % 2 == 0);
  config.edit = drag ? EditKind::drag : EditKind::twist;
  config.url = o.url;
  config.token = o.token;
  config.rate_hz = o.rate_hz;
  config.ack = o.ack;
  config.compact = o.compact;
  config.read_message_max =
      (std::size_t{4} << 20) + 16 * mesh.vertices + 1024 * mesh.control_points;
  return config;
}

using Clients = std::vector<std::shared_ptr<LoadClient>>;

/// Waits until every client has its mesh (or failed); after open_timeout_seconds the others
/// fail. Reports how many are ready on `progress` (if not null).
void wait_opened(const Clients& clients, const LoadOptions& o, std::FILE* progress) {
  const auto opened = [&] {
    for (const auto& c : clients) {
      const auto phase = c->phase();
      if (phase == LoadClient::Phase::connecting || phase == LoadClient::Phase::opening) {
        return false;
      }
    }
    return true;
  };
  if (!wait_until(Clock::now() + milliseconds_of(open_timeout_seconds), opened)) {
    for (const auto& c : clients) {
      c->fail_unless_ready("did not receive its mesh within " +
                           std::to_string(static_cast<int>(open_timeout_seconds)) + " s");
    }
    wait_until(Clock::now() + 2s, opened);
  }
  if (progress != nullptr) {
    std::size_t ready = 0;
    for (const auto& c : clients) ready += c->phase() == LoadClient::Phase::ready;
    std::fprintf(progress,
                 "deformd load: %zu of %zu connections have their mesh; sending for %g s\n", ready,
                 clients.size(), o.duration_seconds);
    std::fflush(progress);
  }
}

/// The sending window: [begin, end).
struct Window {
  Clock::time_point begin, end;
};

/// Sends for o.duration_seconds. All clients run on one clock, a little ahead of now; client
/// i's ticks are i/N of a period after the first's, so that the N clients do not all send at the
/// same instant. Returns when the window ends.
Window send_for_duration(const Clients& clients, const LoadOptions& o) {
  const Clock::time_point begin = Clock::now() + 20ms;
  const Clock::time_point end = begin + std::chrono::duration_cast<Clock::duration>(
                                            std::chrono::duration<double>(o.duration_seconds));
  for (const auto& c : clients) {
    const std::size_t i = c->config().index;
    const double stagger =
        c->config().watcher ? 0.0
                            : static_cast<double>(i) / static_cast<double>(o.clients) / o.rate_hz;
    c->start_sending(
        begin + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(stagger)),
        end);
  }
  std::this_thread::sleep_until(end);
  return {begin, end};
}

/// After the window: every reply and its frame (within drain_timeout_seconds), then every
/// connection of a mesh at the newest revision any of them has (watchers may lag behind): with
/// the senders drained, that is the server's (check_consistency confirms it). Over the
/// WebSockets alone: HTTP requests now could exceed the server's per-address limit. Returns
/// when that holds or its deadline passed.
Clock::time_point settle(const Clients& clients, const std::vector<MeshInfo>& meshes,
                         Clock::time_point end) {
  const Clock::time_point drain_deadline = end + milliseconds_of(drain_timeout_seconds);
  wait_until(drain_deadline, [&] {
    for (const auto& c : clients) {
      if (c->phase() == LoadClient::Phase::failed) continue;
      if (!c->sending_done() || c->unsettled() != 0) return false;
    }
    return true;
  });
  const Clock::time_point catch_up_deadline = std::max(drain_deadline, Clock::now() + 2s);
  wait_until(catch_up_deadline, [&] {
    for (const MeshInfo& mesh : meshes) {
      std::uint64_t newest = 0;
      std::uint64_t oldest = std::numeric_limits<std::uint64_t>::max();
      for (const auto& c : clients) {
        if (c->config().mesh != mesh.id || c->phase() == LoadClient::Phase::failed) continue;
        newest = std::max(newest, c->revision());
        oldest = std::min(oldest, c->revision());
      }
      if (oldest != std::numeric_limits<std::uint64_t>::max() && oldest < newest) return false;
    }
    // COMPACT frames settle with the exact positions shortly after the last one.
    for (const auto& c : clients) {
      if (c->phase() != LoadClient::Phase::failed && !c->exact()) return false;
    }
    return true;
  });
  return Clock::now();
}

/// Each client's results (throws when one does not answer within 10 s), then every client
/// closed (waiting up to 2 s).
std::vector<ClientResult> collect_results(const Clients& clients) {
  std::vector<ClientResult> results;
  for (const auto& c : clients) {
    auto future = c->result();
    if (future.wait_for(10s) != std::future_status::ready) {
      throw std::runtime_error("a client did not answer for its results");
    }
    results.push_back(future.get());
  }
  for (const auto& c : clients) c->close();
  wait_until(Clock::now() + 2s, [&] {
    for (const auto& c : clients) {
      if (!c->closed()) return false;
    }
    return true;
  });
  return results;
}

/// The report's counts, latencies (overall and p99 by tenth of the run) and rates over the
/// window from its begin to `settled`.
LoadReport summarize(const LoadOptions& o, const std::vector<ClientResult>& results,
                     const Window& window, Clock::time_point settled) {
  LoadReport report;
  report.clients = o.clients;
  report.watchers = o.watchers;
  report.meshes = o.meshes;
  report.mode = std::string(mode_name(o.mode));
  report.rate_hz = o.rate_hz;
  report.duration_s = std::chrono::duration<double>(window.end - window.begin).count();
  std::vector<double> latencies;
  std::vector<TimedLatency> timed;
  std::uint64_t frames = 0;
  std::uint64_t bytes = 0;
  for (const ClientResult& r : results) {
    report.commands += r.commands;
    report.errors += r.errors;
    report.busy += r.busy;
    report.throttled += r.throttled;
    report.late += r.late;
    for (const auto& [kind, count] : r.error_kinds) report.error_kinds[kind] += count;
    for (const std::string& sample : r.error_samples) {
      if (report.error_samples.size() < 10) {
        report.error_samples.push_back(client_name(r, o.clients) + ": " + sample);
      }
    }
    latencies.insert(latencies.end(), r.latencies_ms.begin(), r.latencies_ms.end());
    for (std::size_t k = 0; k < r.latencies_ms.size() && k < r.sent_s.size(); ++k) {
      timed.push_back({r.sent_s[k], r.latencies_ms[k]});
    }
    frames += r.frames;
    bytes += r.bytes;
  }
  report.latency_ms = summarize_latencies(std::move(latencies));
  report.p99_by_tenth_ms = p99_by_part(timed, report.duration_s, 10);
  const double seconds = std::chrono::duration<double>(settled - window.begin).count();
  report.updates_per_s = seconds > 0 ? static_cast<double>(frames) / seconds : 0;
  report.mb_per_s = seconds > 0 ? static_cast<double>(bytes) / 1e6 / seconds : 0;
  return report;
}

/// The check: each mesh's PLY export against every connection's copy of it (and its revision
/// unchanged during the download). Sets report.consistent and lists each difference.
void check_consistency(const HttpClient& http, const std::vector<MeshInfo>& meshes,
                       const std::vector<ClientResult>& results, std::size_t clients,
                       LoadReport& report) {
  report.consistent = true;
  for (const MeshInfo& mesh : meshes) {
    const std::string& id = mesh.id;
    const std::uint64_t revision = revision_of(mesh_summary(http, id), id);
    const HttpAnswer answer = get_retrying(http, "/api/meshes/" + id + "/mesh?format=ply", 300s);
    if (answer.status != 200) {
      throw std::runtime_error("GET /api/meshes/" + id +
                               "/mesh?format=ply: " + describe_http_error(answer));
    }
    PlyPositions server;
    try {
      server = read_ply_positions(answer.body);
    } catch (const PlyError& e) {
      throw std::runtime_error("GET /api/meshes/" + id + "/mesh?format=ply: " + e.what());
    }
    const std::uint64_t after = revision_of(mesh_summary(http, id), id);
    if (after != revision) {
      report.consistent = false;
      report.inconsistencies.push_back("mesh " + id + ": its revision went from " +
                                       std::to_string(revision) + " to " + std::to_string(after) +
                                       " during the check (another client editing?)");
    }
    for (const ClientResult& r : results) {
      if (r.mesh != id) continue;
      std::optional<std::string> difference;
      if (!r.has_positions) {
        difference = "never received its mesh";
      } else {
        difference = describe_difference(r.positions, r.revision, server.positions, revision);
        if (difference && !r.connected) *difference += " (its connection was lost)";
      }
      if (difference) {
        report.consistent = false;
        report.inconsistencies.push_back(client_name(r, clients) + ": " + *difference);
      }
    }
  }
}

}  // namespace

LoadReport run_load_test(const LoadOptions& o, std::FILE* progress) {
  const HttpClient http(o.url, o.token);
  if (!o.upload_file.empty()) upload(http, o, progress);
  const std::vector<MeshInfo> meshes = wait_until_ready(http, o.meshes, progress);
  check_memory(o, meshes);

  net::io_context io;
  auto work = net::make_work_guard(io);
  std::vector<std::thread> threads;
  Clients clients;
  const auto stop_io = [&] {
    work.reset();
    io.stop();
    for (std::thread& t : threads) t.join();
    threads.clear();
  };
  for (unsigned t = 0; t < io_threads; ++t) threads.emplace_back([&io] { io.run(); });
  try {
    for (std::size_t c = 0; c < o.clients + o.watchers; ++c) {
      clients.push_back(std::make_shared<LoadClient>(io, client_config(o, meshes, c)));
      clients.back()->start();
    }
    wait_opened(clients, o, progress);
    const Window window = send_for_duration(clients, o);
    const Clock::time_point settled = settle(clients, meshes, window.end);
    const std::vector<ClientResult> results = collect_results(clients);
    stop_io();
    LoadReport report = summarize(o, results, window, settled);
    check_consistency(http, meshes, results, o.clients, report);
    return report;
  } catch (...) {
    for (const auto& c : clients) c->close();
    stop_io();
    throw;
  }
}

int run_load(std::span<const std::string_view> args) {
  const char* env_token = std::getenv("DEFORMD_TOKEN");
  const LoadOptions options = parse_load_options(args, env_token != nullptr ? env_token : "");
  const LoadReport report = run_load_test(options, stderr);
  const std::string text = options.json ? format_report_json(report) : format_report_text(report);
  std::fwrite(text.data(), 1, text.size(), stdout);
  std::fflush(stdout);
  return report.errors == 0 && report.consistent ? 0 : 1;
}

}  // namespace deformd::load
