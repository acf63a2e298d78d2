#pragma once
// Work running on the compute threads, so that a command that runs too long is reported
// (/healthz, /metrics, the log) instead of hanging a thread silently.

#include <chrono>
#include <cstdint>
#include <map>
#include <mutex>
#include <string>
#include <vector>

namespace deformd::server {

class Watchdog {
 public:
  using Clock = std::chrono::steady_clock;

  /// Registers work while it lives (RAII). Movable, not copyable.
  class Scope {
   public:
    Scope(Watchdog& watchdog, std::string what);
    Scope(Scope&& other) noexcept;
    Scope(const Scope&) = delete;
    Scope& operator=(const Scope&) = delete;
    Scope& operator=(Scope&&) = delete;
    ~Scope();

   private:
    Watchdog* watchdog_;
    std::uint64_t token_;
  };

  struct Running {
    std::string what;  ///< e.g. "mesh bunny: twist"
    double seconds = 0;
  };

  /// Work running for longer than `seconds`, longest first. Thread-safe.
  std::vector<Running> running_longer_than(double seconds) const;

 private:
  struct Entry {
    std::string what;
    Clock::time_point started;
  };

  mutable std::mutex mutex_;
  std::uint64_t next_token_ = 1;
  std::map<std::uint64_t, Entry> running_;
};

}  // namespace deformd::server
