#include "id_set.hpp"

#include <algorithm>
#include <stdexcept>
#include <string>

namespace deformd {

void IdSet::reset(std::size_t bound) {
  if (marked_.size() != bound || all_) {
    marked_.assign(bound, 0);
  } else {
    for (const std::uint32_t id : ids_) marked_[id] = 0;
  }
  bound_ = bound;
  all_ = false;
  sorted_ = true;
  ids_.clear();
}

void IdSet::add(std::span<const std::uint32_t> ids) {
  if (all_) return;
  for (const std::uint32_t id : ids) {
    if (id >= bound_) {
      throw std::out_of_range("id " + std::to_string(id) + " not below " + std::to_string(bound_));
    }
    if (marked_[id] == 0) {
      marked_[id] = 1;
      sorted_ = sorted_ && (ids_.empty() || ids_.back() < id);
      ids_.push_back(id);
    }
  }
}

const std::vector<std::uint32_t>& IdSet::sorted() {
  if (all_) {
    if (ids_.size() != bound_) {
      for (const std::uint32_t id : ids_) marked_[id] = 0;
      ids_.resize(bound_);
      for (std::size_t i = 0; i < bound_; ++i) ids_[i] = static_cast<std::uint32_t>(i);
      std::fill(marked_.begin(), marked_.end(), std::uint8_t{1});
    }
    return ids_;
  }
  if (sorted_) return ids_;
  // A scan of the marks costs the bound; sorting costs k log k: take the cheaper.
  const std::size_t k = ids_.size();
  if (k * 16 >= bound_) {
    std::size_t out = 0;
    for (std::size_t i = 0; i < bound_; ++i) {
      if (marked_[i] != 0) ids_[out++] = static_cast<std::uint32_t>(i);
    }
  } else {
    std::sort(ids_.begin(), ids_.end());
  }
  sorted_ = true;
  return ids_;
}

}  // namespace deformd
