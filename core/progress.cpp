#include "progress.hpp"

#include <algorithm>
#include <chrono>

#include "model.hpp"

namespace deformd::detail {
namespace {

std::int64_t now_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

/// Holds a reporter's busy flag: spins for it, or tries once.
class BusyGuard {
 public:
  BusyGuard(std::atomic<bool>& busy, bool wait) : busy_(busy) {
    held_ = !busy_.exchange(true, std::memory_order_acquire);
    while (wait && !held_) held_ = !busy_.exchange(true, std::memory_order_acquire);
  }
  ~BusyGuard() {
    if (held_) busy_.store(false, std::memory_order_release);
  }
  BusyGuard(const BusyGuard&) = delete;
  BusyGuard& operator=(const BusyGuard&) = delete;
  bool held() const { return held_; }

 private:
  std::atomic<bool>& busy_;
  bool held_ = false;
};

}  // namespace

ProgressReporter::ProgressReporter(const PrecomputeControl& control)
    : control_(control), active_(static_cast<bool>(control.progress)) {}

void ProgressReporter::begin_stage(PrecomputeStage stage) {
  if (!active_) return;
  throw_if_cancelled();
  BusyGuard guard(busy_, true);
  stage_ = stage;
  last_fraction_ = 0;
  call(0, now_ns());
}

void ProgressReporter::end_stage() {
  if (!active_) return;
  throw_if_cancelled();
  BusyGuard guard(busy_, true);
  call(1, now_ns());
}

void ProgressReporter::report(double fraction) {
  throw_if_cancelled();
  const std::int64_t now = now_ns();
  if (now < due_.load(std::memory_order_relaxed)) return;
  BusyGuard guard(busy_, false);
  // Another thread is reporting, or has just reported.
  if (!guard.held() || now < due_.load(std::memory_order_relaxed)) return;
  throw_if_cancelled();
  call(fraction, now);
}

void ProgressReporter::throw_if_cancelled() const {
  if (cancelled_.load(std::memory_order_relaxed)) {
    throw PrecomputeCancelled(std::string("precompute cancelled during the ") + stage_name(stage_) +
                              " stage");
  }
}

void ProgressReporter::call(double fraction, std::int64_t now) {
  // Not NaN-safe on purpose: fractions are computed from counts.
  last_fraction_ = std::max(last_fraction_, std::clamp(fraction, 0.0, 1.0));
  // Until the call returns no other thread reports; the interval runs from its start.
  due_.store(now + min_interval_ns, std::memory_order_relaxed);
  if (!control_.progress(stage_, last_fraction_)) {
    cancelled_.store(true, std::memory_order_relaxed);
    throw_if_cancelled();
  }
}

}  // namespace deformd::detail
