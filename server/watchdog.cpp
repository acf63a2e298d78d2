#include "server/watchdog.hpp"

#include <algorithm>
#include <utility>

namespace deformd::server {

Watchdog::Scope::Scope(Watchdog& watchdog, std::string what) : watchdog_(&watchdog) {
  std::lock_guard lock(watchdog.mutex_);
  token_ = watchdog.next_token_++;
  watchdog.running_.emplace(token_, Entry{std::move(what), Clock::now()});
}

Watchdog::Scope::Scope(Scope&& other) noexcept
    : watchdog_(std::exchange(other.watchdog_, nullptr)), token_(other.token_) {}

Watchdog::Scope::~Scope() {
  if (!watchdog_) return;
  std::lock_guard lock(watchdog_->mutex_);
  watchdog_->running_.erase(token_);
}

std::vector<Watchdog::Running> Watchdog::running_longer_than(double seconds) const {
  const auto now = Clock::now();
  std::vector<Running> out;
  {
    std::lock_guard lock(mutex_);
    for (const auto& [token, entry] : running_) {
      const double s = std::chrono::duration<double>(now - entry.started).count();
      if (s > seconds) out.push_back({entry.what, s});
    }
  }
  std::sort(out.begin(), out.end(),
            [](const Running& a, const Running& b) { return a.seconds > b.seconds; });
  return out;
}

}  // namespace deformd::server
