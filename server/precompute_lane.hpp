#pragma once
// The precompute lane: the threads that read uploads and precompute meshes, apart from the
// compute pool that applies commands to ready meshes (PROTOCOL.md 4, "Lanes").

#include <condition_variable>
#include <cstddef>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

namespace deformd::server {

/// A FIFO of jobs run by `threads` threads of their own (apart from the threads that apply
/// commands), at nice `nice` (0: the process's priority; 19: the lowest). At most
/// `threads` jobs run at once; the others wait in order, and queue_position() tells a waiting
/// job's place. Thread-safe.
class PrecomputeLane {
 public:
  /// A queued job. `run` gets whether the lane is stopping (then it should end soon, without
  /// doing its work).
  struct Job {
    std::string key;  ///< for queue_position (a mesh id)
    std::function<void(bool stopping)> run;
  };

  /// threads >= 1; nice 0..19 (raising it is always allowed).
  PrecomputeLane(unsigned threads, int nice);
  /// stop(), then joins the threads.
  ~PrecomputeLane();
  PrecomputeLane(const PrecomputeLane&) = delete;
  PrecomputeLane& operator=(const PrecomputeLane&) = delete;

  /// Queues `job` at the end.
  void post(std::string key, std::function<void(bool stopping)> run);
  /// 0: the job with `key` is running or not queued; k >= 1: it waits behind k - 1 others.
  std::size_t queue_position(const std::string& key) const;
  /// Jobs waiting (not running).
  std::size_t waiting() const;
  /// Jobs running now.
  std::size_t running() const;
  /// Queued jobs still run, each told stopping = true; new posts too. Idempotent.
  void stop();
  /// stop(), then waits for the threads to end.
  void join();

 private:
  void run_thread(int nice);

  mutable std::mutex mutex_;
  std::condition_variable wake_;
  std::deque<Job> queue_;
  std::size_t running_ = 0;
  bool stopping_ = false;
  std::vector<std::thread> threads_;
};

}  // namespace deformd::server
