#pragma once
// The memory a server may use (--max-memory): meshes (with their control points, weights and
// editor state), their edit history and the connections' send queues draw from one budget.
// Work that would not fit is refused before it allocates.

#include <array>
#include <atomic>
#include <cstddef>
#include <cstdint>

namespace deformd::server {

enum class MemoryUse : std::uint8_t { meshes, history, send_queues };
inline constexpr std::size_t memory_use_count = 3;

/// "meshes", "history", "send_queues" (the /metrics labels).
const char* memory_use_name(MemoryUse use);

/// The default --max-memory: half of the machine's physical memory (sysconf), 1 GiB when it
/// cannot be read.
std::size_t default_memory_budget();

/// Thread-safe counters against one limit.
class MemoryBudget {
 public:
  explicit MemoryBudget(std::size_t limit) : limit_(limit) {}

  std::size_t limit() const { return limit_; }
  std::size_t used() const { return used_.load(std::memory_order_relaxed); }
  std::size_t used(MemoryUse use) const {
    return by_use_[static_cast<std::size_t>(use)].load(std::memory_order_relaxed);
  }
  std::size_t available() const {
    const std::size_t u = used();
    return u >= limit_ ? 0 : limit_ - u;
  }

  /// Reserves `bytes` for `use` when they fit under the limit; false (nothing reserved) else.
  bool try_reserve(MemoryUse use, std::size_t bytes);
  /// Counts `bytes` already held (may go over the limit: the caller then gives something up).
  void add(MemoryUse use, std::size_t bytes);
  /// Gives back `bytes` reserved or added for `use` before.
  void release(MemoryUse use, std::size_t bytes);

 private:
  const std::size_t limit_;
  std::atomic<std::size_t> used_{0};
  std::array<std::atomic<std::size_t>, memory_use_count> by_use_{};
};

}  // namespace deformd::server
