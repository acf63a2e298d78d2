#include "server/memory_budget.hpp"

#include <unistd.h>

namespace deformd::server {

const char* memory_use_name(MemoryUse use) {
  switch (use) {
    case MemoryUse::meshes:
      return "meshes";
    case MemoryUse::history:
      return "history";
    case MemoryUse::send_queues:
      return "send_queues";
  }
  return "meshes";
}

std::size_t default_memory_budget() {
  const long pages = sysconf(_SC_PHYS_PAGES);
  const long page_size = sysconf(_SC_PAGE_SIZE);
  if (pages <= 0 || page_size <= 0) return std::size_t{1} << 30;
  return static_cast<std::size_t>(pages) / 2 * static_cast<std::size_t>(page_size);
}

bool MemoryBudget::try_reserve(MemoryUse use, std::size_t bytes) {
  std::size_t current = used_.load(std::memory_order_relaxed);
  do {
    if (bytes > limit_ || current > limit_ - bytes) return false;
  } while (!used_.compare_exchange_weak(current, current + bytes, std::memory_order_relaxed));
  by_use_[static_cast<std::size_t>(use)].fetch_add(bytes, std::memory_order_relaxed);
  return true;
}

void MemoryBudget::add(MemoryUse use, std::size_t bytes) {
  used_.fetch_add(bytes, std::memory_order_relaxed);
  by_use_[static_cast<std::size_t>(use)].fetch_add(bytes, std::memory_order_relaxed);
}

void MemoryBudget::release(MemoryUse use, std::size_t bytes) {
  used_.fetch_sub(bytes, std::memory_order_relaxed);
  by_use_[static_cast<std::size_t>(use)].fetch_sub(bytes, std::memory_order_relaxed);
}

}  // namespace deformd::server
