#include "server/precompute_lane.hpp"

#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <algorithm>

namespace deformd::server {
namespace {

/// The calling thread to nice `nice` (Linux: per thread); 0 leaves it as it is.
void lower_own_priority(int nice) {
  if (nice <= 0) return;
  const auto tid = static_cast<id_t>(::syscall(SYS_gettid));
  ::setpriority(PRIO_PROCESS, tid, nice);
}

}  // namespace

PrecomputeLane::PrecomputeLane(unsigned threads, int nice) {
  for (unsigned i = 0; i < std::max(1u, threads); ++i) {
    threads_.emplace_back([this, nice] { run_thread(nice); });
  }
}

PrecomputeLane::~PrecomputeLane() {
  join();
}

void PrecomputeLane::post(std::string key, std::function<void(bool stopping)> run) {
  {
    std::lock_guard lock(mutex_);
    queue_.push_back(Job{std::move(key), std::move(run)});
  }
  wake_.notify_one();
}

std::size_t PrecomputeLane::queue_position(const std::string& key) const {
  std::lock_guard lock(mutex_);
  for (std::size_t i = 0; i < queue_.size(); ++i) {
    if (queue_[i].key == key) return i + 1;
  }
  return 0;
}

std::size_t PrecomputeLane::waiting() const {
  std::lock_guard lock(mutex_);
  return queue_.size();
}

std::size_t PrecomputeLane::running() const {
  std::lock_guard lock(mutex_);
  return running_;
}

void PrecomputeLane::stop() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
  }
  wake_.notify_all();
}

void PrecomputeLane::join() {
  stop();
  for (auto& t : threads_) {
    if (t.joinable()) t.join();
  }
  // Posted after the threads ended: run here, told to stop.
  for (;;) {
    Job job;
    {
      std::lock_guard lock(mutex_);
      if (queue_.empty()) return;
      job = std::move(queue_.front());
      queue_.pop_front();
    }
    job.run(true);
  }
}

void PrecomputeLane::run_thread(int nice) {
  lower_own_priority(nice);
  for (;;) {
    Job job;
    bool stopping;
    {
      std::unique_lock lock(mutex_);
      wake_.wait(lock, [&] { return stopping_ || !queue_.empty(); });
      if (queue_.empty()) return;  // stopping, nothing left
      job = std::move(queue_.front());
      queue_.pop_front();
      stopping = stopping_;
      ++running_;
    }
    try {
      job.run(stopping);
    } catch (...) {
      // A job catches what its work throws; this is what reporting it threw. The lane runs on.
    }
    std::lock_guard lock(mutex_);
    --running_;
  }
}

}  // namespace deformd::server
