#pragma once
// A set of vertex ids below a bound, for the union of what several edits changed: adding is O(1)
// per id (a mark per id), and the ids come back ascending without sorting the whole input.

#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

namespace deformd {

/// The union of id lists (each id < bound). The marks are kept between uses, so a reused set
/// allocates only when the bound grows.
class IdSet {
 public:
  /// Empties the set for ids below `bound`.
  void reset(std::size_t bound);
  /// Adds `ids` (each < bound: checked: std::out_of_range, with the ids before it added;
  /// duplicates allowed).
  void add(std::span<const std::uint32_t> ids);
  /// Every id below the bound is in the set from now on.
  void add_all() { all_ = true; }
  bool all() const { return all_; }
  /// How many distinct ids (the bound when all()).
  std::size_t size() const { return all_ ? bound_ : ids_.size(); }
  /// The distinct ids in ascending order (every id below the bound when all()). Valid until
  /// the next add or reset. O(k log k) for k ids, or O(bound) when k is a large share of it.
  const std::vector<std::uint32_t>& sorted();

 private:
  std::size_t bound_ = 0;
  bool all_ = false;
  bool sorted_ = true;
  std::vector<std::uint8_t> marked_;  // bound_ entries, 1 where ids_ holds the id
  std::vector<std::uint32_t> ids_;    // distinct, in order of first addition until sorted()
};

}  // namespace deformd
