#pragma once
// Compressed rows (CSR) built by a counting sort: the one builder every vertex -> faces,
// vertex -> neighbours, cell -> triangles and column <-> row table of core/ uses.
//
// The layout: rows 0 .. row_count - 1; `offsets` has row_count + 1 ascending entries with
// offsets[0] = 0 and offsets[row_count] = the number of entries; row r's items sit at
// [offsets[r], offsets[r + 1]) of the item array(s), in the order they were placed.
//
// Two passes over the same entries: count_rows() counts each row's entries and returns the
// offsets; fill_rows() hands out each entry's slot. build_rows() does both for one item array.

#include <cstddef>
#include <cstdint>
#include <limits>
#include <stdexcept>
#include <vector>

namespace deformd {

/// The offsets of rows whose entries `for_each_entry` names: it is called once as
/// `for_each_entry(add)` and must call `add(row)` once per entry, every row < row_count (a
/// pre-condition of the callers, not checked in the loop).
/// Returns row_count + 1 offsets as described above. Throws std::length_error when there are
/// 2^32 entries or more (the offsets are 32-bit).
template <class ForEachEntry>
std::vector<std::uint32_t> count_rows(std::size_t row_count, ForEachEntry&& for_each_entry) {
  std::vector<std::uint32_t> offsets(row_count + 1, 0);
  std::uint32_t* const counts = offsets.data() + 1;
  for_each_entry([counts](std::size_t row) { ++counts[row]; });
  // Summed in 64 bits so that an overflowing total is seen, not wrapped.
  std::uint64_t total = 0;
  for (std::size_t r = 0; r < row_count; ++r) {
    total += counts[r];
    if (total > std::numeric_limits<std::uint32_t>::max()) {
      throw std::length_error("count_rows: 2^32 entries or more");
    }
    counts[r] = static_cast<std::uint32_t>(total);
  }
  return offsets;
}

/// The placing pass over the entries counted by count_rows(): `for_each_entry(slot)` is called
/// once and must call `slot(row)` once per entry, for the same rows with the same multiplicity
/// as the counting pass; each call returns the next free index of that row (in the item arrays,
/// which the caller sized to offsets.back()). Entries of a row keep the order of the calls.
template <class ForEachEntry>
void fill_rows(const std::vector<std::uint32_t>& offsets, ForEachEntry&& for_each_entry) {
  if (offsets.empty()) return;
  std::vector<std::uint32_t> next(offsets.begin(), offsets.end() - 1);
  std::uint32_t* const cursor = next.data();
  for_each_entry([cursor](std::size_t row) -> std::size_t { return cursor[row]++; });
}

/// Both passes for one item array: `for_each_entry(emit)` is called twice and must call
/// `emit(row, item)` for every entry, the same sequence both times (row < row_count). Fills
/// `offsets` (row_count + 1) and `items` (one per entry, each row in emission order).
template <class Item, class ForEachEntry>
void build_rows(std::size_t row_count, ForEachEntry&& for_each_entry,
                std::vector<std::uint32_t>& offsets, std::vector<Item>& items) {
  offsets = count_rows(row_count, [&](auto&& add) {
    for_each_entry([&add](std::size_t row, const Item&) { add(row); });
  });
  items.resize(offsets.back());
  fill_rows(offsets, [&](auto&& slot) {
    for_each_entry([&](std::size_t row, const Item& item) { items[slot(row)] = item; });
  });
}

}  // namespace deformd
