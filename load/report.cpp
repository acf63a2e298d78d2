#include "load/report.hpp"

#include <cmath>
#include <cstdio>

#include <nlohmann/json.hpp>

namespace deformd::load {
namespace {

std::string format(const char* pattern, double value) {
  char buffer[64];
  std::snprintf(buffer, sizeof buffer, pattern, value);
  return buffer;
}

/// `value` rounded to 3 decimals (microseconds for milliseconds): JSON without noise digits.
double rounded(double value) {
  return std::isfinite(value) ? std::round(value * 1000) / 1000 : 0;
}

}  // namespace

std::string format_report_text(const LoadReport& r) {
  std::string meshes;
  for (const std::string& mesh : r.meshes) meshes += (meshes.empty() ? "" : ", ") + mesh;
  std::string out;
  out += "clients:          " + std::to_string(r.clients) + " sending (" + r.mode + ", " +
         format("%g", r.rate_hz) + " Hz each) + " + std::to_string(r.watchers) + " watcher" +
         (r.watchers == 1 ? "" : "s") + " on " + std::to_string(r.meshes.size()) + " mesh" +
         (r.meshes.size() == 1 ? "" : "es") + " (" + meshes + ")\n";
  out += "duration:         " + format("%.2f", r.duration_s) + " s\n";
  out += "commands sent:    " + std::to_string(r.commands) + " (" +
         format("%.1f", r.commands_per_s()) + "/s)\n";
  if (r.throttled > 0) {
    out += "not sent:         " + std::to_string(r.throttled) +
           " ticks (a client had too many unanswered commands)\n";
  }
  if (r.late > 0) {
    out += "not sent:         " + std::to_string(r.late) +
           " ticks (the tool fell over 100 ms behind its schedule: short of CPU?)\n";
  }
  const LatencySummary& l = r.latency_ms;
  out += "latency ms:       p50 " + format("%.3f", l.p50) + "  p90 " + format("%.3f", l.p90) +
         "  p99 " + format("%.3f", l.p99) + "  max " + format("%.3f", l.max) + "  (" +
         std::to_string(l.count) + " timed)\n";
  if (!r.p99_by_tenth_ms.empty()) {
    out += "p99 ms by tenth:  ";
    for (std::size_t i = 0; i < r.p99_by_tenth_ms.size(); ++i) {
      if (i > 0) out += ' ';
      out += format("%.1f", r.p99_by_tenth_ms[i]);
    }
    out += "\n";
  }
  out +=
      "updates received: " + format("%.1f", r.updates_per_s) + "/s (binary frames, all clients)\n";
  out += "received:         " + format("%.3f", r.mb_per_s) + " MB/s\n";
  out += "errors:           " + std::to_string(r.errors);
  if (!r.error_kinds.empty()) {
    std::string kinds;
    for (const auto& [kind, count] : r.error_kinds) {
      kinds += (kinds.empty() ? "" : ", ") + kind + " " + std::to_string(count);
    }
    out += " (" + kinds + ")";
  }
  out += "\n";
  for (const std::string& sample : r.error_samples) out += "  " + sample + "\n";
  out += "busy answers:     " + std::to_string(r.busy) + "\n";
  out += std::string("consistent:       ") + (r.consistent ? "yes" : "no") + "\n";
  for (const std::string& line : r.inconsistencies) out += "  " + line + "\n";
  return out;
}

std::string format_report_json(const LoadReport& r) {
  nlohmann::ordered_json j;
  j["clients"] = r.clients;
  j["duration_s"] = rounded(r.duration_s);
  j["commands"] = r.commands;
  j["errors"] = r.errors;
  j["busy"] = r.busy;
  j["latency_ms"] = {{"p50", rounded(r.latency_ms.p50)},
                     {"p90", rounded(r.latency_ms.p90)},
                     {"p99", rounded(r.latency_ms.p99)},
                     {"max", rounded(r.latency_ms.max)}};
  j["updates_per_s"] = rounded(r.updates_per_s);
  j["mb_per_s"] = rounded(r.mb_per_s);
  j["consistent"] = r.consistent;
  return j.dump() + "\n";
}

}  // namespace deformd::load
