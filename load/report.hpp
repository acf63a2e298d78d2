#pragma once
// The summary `deformd load` prints: human-readable lines, or one JSON object (--json).

#include <cstddef>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "load/stats.hpp"

namespace deformd::load {

struct LoadReport {
  std::size_t clients = 0;  ///< sending clients
  std::size_t watchers = 0;
  std::vector<std::string> meshes;
  std::string mode;             ///< drag, twist or mixed
  double rate_hz = 0;           ///< per sending client
  double duration_s = 0;        ///< the sending time, measured
  std::uint64_t commands = 0;   ///< commands sent
  std::uint64_t errors = 0;     ///< error_kinds adds up to it
  std::uint64_t busy = 0;       ///< replies with error code busy
  std::uint64_t throttled = 0;  ///< ticks not sent: a client had too many unanswered commands
  std::uint64_t late = 0;       ///< ticks not sent: the tool itself fell behind (CPU)
  LatencySummary latency_ms;
  /// p99 latency of the commands sent in each tenth of the sending time (flat when the server
  /// keeps up; growing when its queues do).
  std::vector<double> p99_by_tenth_ms;
  /// Binary frames received a second, all clients and watchers together, and megabytes (10^6
  /// bytes, text and binary) a second, over the time from the start of sending to the end of the
  /// wait for the last replies and frames.
  double updates_per_s = 0;
  double mb_per_s = 0;
  bool consistent = false;
  std::map<std::string, std::uint64_t> error_kinds;
  std::vector<std::string> error_samples;    ///< "client 3: ...", a few
  std::vector<std::string> inconsistencies;  ///< "client 3 (mesh bunny): vertex 17: ..."

  double commands_per_s() const { return duration_s > 0 ? commands / duration_s : 0; }
};

/// Lines "clients: ...", "duration: ...", "commands sent: ...", "latency ms: p50 ... p90 ...
/// p99 ... max ...", "p99 ms by tenth: ...", "updates received: ...", "received: ... MB/s",
/// "errors: ...", "busy answers: ...", "consistent: yes|no", with the error kinds, a few error
/// messages and every inconsistency (client and first differing vertex) after them.
std::string format_report_text(const LoadReport& report);

/// One JSON object on one line (and a newline) with exactly the keys clients, duration_s,
/// commands, errors, busy, latency_ms {p50, p90, p99, max}, updates_per_s, mb_per_s and
/// consistent (true/false). Latencies are 0 when no command completed.
std::string format_report_json(const LoadReport& report);

}  // namespace deformd::load
