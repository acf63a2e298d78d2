#pragma once
// Counters of the running server, rendered in the Prometheus text format (PROTOCOL.md 3.1).

#include <array>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <map>
#include <mutex>
#include <string>

namespace deformd::server {

/// Thread-safe counters. Everything is lock-free except the per-status HTTP counter.
class Metrics {
 public:
  static constexpr std::array<double, 12> latency_buckets{0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025,
                                                          0.05,   0.1,   0.25,   0.5,   1.0,  2.5};

  std::atomic<std::int64_t> connections{0};         ///< open WebSocket connections
  std::atomic<std::uint64_t> connections_total{0};  ///< accepted WebSocket connections
  std::atomic<std::uint64_t> commands_ok{0};
  std::atomic<std::uint64_t> commands_error{0};
  std::atomic<std::uint64_t> commands_busy{0};       ///< of commands_error: answered busy
  std::atomic<std::uint64_t> commands_coalesced{0};  ///< superseded by a later one (1.2)
  std::atomic<std::uint64_t> bytes_sent{0};
  std::atomic<std::uint64_t> frames_coalesced{0};
  std::atomic<std::uint64_t> tls_handshake_failures{0};  ///< connections that failed TLS

  /// One command's time from receipt to applied, seconds.
  void observe_command(double seconds);
  void count_http(unsigned status);

  /// The exposition text. meshes_by_state: e.g. {"ready": 2, "precomputing": 1}.
  std::string render(const std::map<std::string, std::size_t>& meshes_by_state) const;

 private:
  std::array<std::atomic<std::uint64_t>, latency_buckets.size() + 1> latency_counts_{};
  std::atomic<std::uint64_t> latency_sum_ns_{0};
  mutable std::mutex http_mutex_;
  std::map<unsigned, std::uint64_t> http_by_status_;
};

/// Resident set size of this process in bytes (0 where /proc is not available).
std::size_t resident_memory_bytes();

}  // namespace deformd::server
