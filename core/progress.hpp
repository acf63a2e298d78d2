#pragma once
// Internal: how the stages of a precompute report their progress and notice a cancellation.
// The public side (PrecomputeStage, PrecomputeControl, PrecomputeCancelled) is in model.hpp;
// the stage functions take a detail::Progress so that they need not know it.

#include <algorithm>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace deformd {

enum class PrecomputeStage;  // model.hpp
struct PrecomputeControl;

namespace detail {

/// The one reporter of a precompute run: it calls PrecomputeControl::progress, never twice at
/// once (an atomic flag: a thread that finds another one reporting skips its report), at most
/// once per min_interval_ns between the start and end of a stage, with the fraction clamped to
/// [0, 1] and kept non-decreasing within the stage; once the callback returned false, every
/// report() and throw_if_cancelled() throws PrecomputeCancelled.
class ProgressReporter {
 public:
  /// The least time between two reports within a stage (the callback asks for one at least
  /// every ~100 ms: this leaves room for the work between two report() calls).
  static constexpr std::int64_t min_interval_ns = 25'000'000;

  /// `control` must outlive the reporter; an empty control.progress makes every call a no-op.
  explicit ProgressReporter(const PrecomputeControl& control);

  bool active() const { return active_; }

  /// Reports (stage, 0). Pre-condition: no stage function is running (called between stages).
  void begin_stage(PrecomputeStage stage);
  /// Reports (the running stage, 1). Same pre-condition.
  void end_stage();

  /// Reports `fraction` of the running stage when the last report is at least min_interval_ns
  /// old and no other thread is reporting; otherwise returns at the cost of one clock read.
  /// Thread-safe. Throws PrecomputeCancelled when the callback returns false (or did before).
  void report(double fraction);

  /// Throws PrecomputeCancelled once the callback has returned false.
  void throw_if_cancelled() const;

 private:
  /// Calls the callback for the running stage; pre-condition: busy_ held.
  void call(double fraction, std::int64_t now);

  const PrecomputeControl& control_;
  const bool active_;
  std::atomic<bool> busy_{false};
  std::atomic<bool> cancelled_{false};
  std::atomic<std::int64_t> due_{0};  ///< steady_clock ns before which report() skips
  PrecomputeStage stage_{};           ///< the running stage (an opaque enum is complete)
  double last_fraction_ = 0;          ///< the last fraction reported in it; under busy_
};

/// A share [begin, begin + span) of the running stage's fraction, handed to the functions a
/// stage runs so that each of their parts reports within the stage. Default-constructed: inactive,
/// every call costs one branch. Cheap to copy.
class Progress {
 public:
  Progress() = default;
  explicit Progress(ProgressReporter* reporter)
      : reporter_(reporter && reporter->active() ? reporter : nullptr) {}

  bool active() const { return reporter_ != nullptr; }

  /// The share [from, to) of this one (0 <= from <= to <= 1).
  Progress part(double from, double to) const {
    Progress p = *this;
    p.begin_ = begin_ + span_ * from;
    p.span_ = span_ * (to - from);
    return p;
  }

  /// Reports `fraction` (0..1) of this share done. Call it per chunk of work (every ~1 ms at
  /// most: it reads the clock), not per item. Thread-safe; throws PrecomputeCancelled.
  void report(double fraction) const {
    if (reporter_) reporter_->report(begin_ + span_ * fraction);
  }
  /// report(done / total); nothing for total 0.
  void report(std::size_t done, std::size_t total) const {
    if (reporter_ && total > 0) {
      reporter_->report(begin_ + span_ * static_cast<double>(done) / static_cast<double>(total));
    }
  }
  /// Throws PrecomputeCancelled once the callback has returned false.
  void throw_if_cancelled() const {
    if (reporter_) reporter_->throw_if_cancelled();
  }

 private:
  ProgressReporter* reporter_ = nullptr;
  double begin_ = 0, span_ = 1;
};

/// v.resize(n) for an empty `v`, reporting between steps of 4 MB when `progress` is active (so
/// that zeroing and first touching a large array is not a silent stretch). Same contents and
/// capacity either way.
template <typename T>
void resize_reporting(std::vector<T>& v, std::size_t n, const Progress& progress) {
  if (!progress.active()) {
    v.resize(n);
    return;
  }
  v.reserve(n);
  constexpr std::size_t step = std::max<std::size_t>(1, (std::size_t{4} << 20) / sizeof(T));
  while (v.size() < n) {
    v.resize(std::min(n, v.size() + step));
    progress.report(v.size(), n);
  }
}

}  // namespace detail
}  // namespace deformd
