#include "server/metrics.hpp"

#include <unistd.h>

#include <cstdio>
#include <fstream>
#include <sstream>

namespace deformd::server {

void Metrics::observe_command(double seconds) {
  std::size_t bucket = 0;
  while (bucket < latency_buckets.size() && seconds > latency_buckets[bucket]) ++bucket;
  latency_counts_[bucket].fetch_add(1, std::memory_order_relaxed);
  latency_sum_ns_.fetch_add(static_cast<std::uint64_t>(seconds * 1e9), std::memory_order_relaxed);
}

void Metrics::count_http(unsigned status) {
  std::lock_guard lock(http_mutex_);
  ++http_by_status_[status];
}

std::string Metrics::render(const std::map<std::string, std::size_t>& meshes_by_state) const {
  std::ostringstream out;
  auto metric = [&](const char* name, const char* type, const char* help) {
    out << "# HELP " << name << ' ' << help << "\n# TYPE " << name << ' ' << type << '\n';
  };
  metric("deformd_connections", "gauge", "Open WebSocket connections.");
  out << "deformd_connections " << connections.load() << '\n';
  metric("deformd_connections_total", "counter", "WebSocket connections accepted.");
  out << "deformd_connections_total " << connections_total.load() << '\n';
  metric("deformd_http_requests_total", "counter", "HTTP requests answered, by status.");
  {
    std::lock_guard lock(http_mutex_);
    for (const auto& [status, count] : http_by_status_) {
      out << "deformd_http_requests_total{code=\"" << status << "\"} " << count << '\n';
    }
  }
  metric("deformd_commands_total", "counter", "Edit commands, by result.");
  out << "deformd_commands_total{result=\"ok\"} " << commands_ok.load() << '\n';
  out << "deformd_commands_total{result=\"error\"} " << commands_error.load() << '\n';
  metric("deformd_commands_busy_total", "counter",
         "Edit commands answered busy (a full queue or too many in flight).");
  out << "deformd_commands_busy_total " << commands_busy.load() << '\n';
  metric("deformd_commands_coalesced_total", "counter",
         "Edit commands superseded by a later one of their gesture and not applied themselves.");
  out << "deformd_commands_coalesced_total " << commands_coalesced.load() << '\n';
  metric("deformd_command_seconds", "histogram", "Time from receipt to applied.");
  std::uint64_t cumulative = 0;
  for (std::size_t b = 0; b < latency_buckets.size(); ++b) {
    cumulative += latency_counts_[b].load();
    out << "deformd_command_seconds_bucket{le=\"" << latency_buckets[b] << "\"} " << cumulative
        << '\n';
  }
  cumulative += latency_counts_.back().load();
  out << "deformd_command_seconds_bucket{le=\"+Inf\"} " << cumulative << '\n';
  out << "deformd_command_seconds_sum " << static_cast<double>(latency_sum_ns_.load()) * 1e-9
      << '\n';
  out << "deformd_command_seconds_count " << cumulative << '\n';
  metric("deformd_bytes_sent_total", "counter",
         "WebSocket bytes written to the sockets (handed to the kernel).");
  out << "deformd_bytes_sent_total " << bytes_sent.load() << '\n';
  metric("deformd_frames_coalesced_total", "counter",
         "Position frames dropped for slow clients (replaced by a full state).");
  out << "deformd_frames_coalesced_total " << frames_coalesced.load() << '\n';
  metric("deformd_tls_handshake_failures_total", "counter",
         "Connections closed because their TLS handshake failed (--tls-cert).");
  out << "deformd_tls_handshake_failures_total " << tls_handshake_failures.load() << '\n';
  metric("deformd_meshes", "gauge", "Meshes held, by state.");
  for (const char* state : {"precomputing", "ready", "failed"}) {
    const auto it = meshes_by_state.find(state);
    out << "deformd_meshes{state=\"" << state << "\"} "
        << (it == meshes_by_state.end() ? 0 : it->second) << '\n';
  }
  metric("deformd_memory_bytes", "gauge", "Resident set size.");
  out << "deformd_memory_bytes " << resident_memory_bytes() << '\n';
  return out.str();
}

std::size_t resident_memory_bytes() {
  std::ifstream statm("/proc/self/statm");
  std::size_t total_pages = 0, resident_pages = 0;
  if (!(statm >> total_pages >> resident_pages)) return 0;
  return resident_pages * static_cast<std::size_t>(sysconf(_SC_PAGESIZE));
}

}  // namespace deformd::server
