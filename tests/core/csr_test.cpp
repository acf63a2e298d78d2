#include "core/csr.hpp"

#include <gtest/gtest.h>

#include <random>
#include <utility>
#include <vector>

namespace deformd {
namespace {

using Entries = std::vector<std::pair<std::uint32_t, int>>;

/// The oracle: a list per row, appended in entry order.
std::vector<std::vector<int>> rows_by_lists(std::size_t row_count, const Entries& entries) {
  std::vector<std::vector<int>> rows(row_count);
  for (const auto& [row, item] : entries) rows[row].push_back(item);
  return rows;
}

TEST(Csr, BuildRowsEqualsListsPerRowInEntryOrder) {
  std::mt19937 random(3);
  for (const auto& [row_count, entry_count] :
       {std::pair{1u, 0u}, std::pair{1u, 9u}, std::pair{7u, 0u}, std::pair{50u, 3u},
        std::pair{50u, 2000u}, std::pair{3000u, 500u}}) {
    SCOPED_TRACE(std::to_string(row_count) + " rows, " + std::to_string(entry_count) + " entries");
    std::uniform_int_distribution<std::uint32_t> row(0, row_count - 1);
    Entries entries(entry_count);
    for (std::size_t k = 0; k < entries.size(); ++k) entries[k] = {row(random), int(k)};
    std::vector<std::uint32_t> offsets;
    std::vector<int> items;
    int passes = 0;
    build_rows(
        row_count,
        [&](auto&& emit) {
          ++passes;
          for (const auto& [r, item] : entries) emit(r, item);
        },
        offsets, items);
    EXPECT_EQ(passes, 2);
    ASSERT_EQ(offsets.size(), row_count + 1);
    EXPECT_EQ(offsets.front(), 0u);
    EXPECT_EQ(offsets.back(), entry_count);
    ASSERT_EQ(items.size(), entry_count);
    const auto oracle = rows_by_lists(row_count, entries);
    for (std::size_t r = 0; r < row_count; ++r) {
      ASSERT_LE(offsets[r], offsets[r + 1]);
      EXPECT_EQ(std::vector<int>(items.begin() + offsets[r], items.begin() + offsets[r + 1]),
                oracle[r])
          << "row " << r;
    }
  }
}

TEST(Csr, CountThenFillPlacesSeveralArraysAtOneSlot) {
  // The transposition of weights.cpp: a slot written in two arrays.
  const Entries entries{{2, 10}, {0, 11}, {2, 12}, {2, 13}, {1, 14}, {0, 15}};
  const std::vector<std::uint32_t> offsets = count_rows(4, [&](auto&& add) {
    for (const auto& e : entries) add(e.first);
  });
  EXPECT_EQ(offsets, (std::vector<std::uint32_t>{0, 2, 3, 6, 6}));
  std::vector<int> items(offsets.back()), twice(offsets.back());
  fill_rows(offsets, [&](auto&& slot_of) {
    for (const auto& [row, item] : entries) {
      const std::size_t slot = slot_of(row);
      items[slot] = item;
      twice[slot] = 2 * item;
    }
  });
  EXPECT_EQ(items, (std::vector<int>{11, 15, 14, 10, 12, 13}));
  EXPECT_EQ(twice, (std::vector<int>{22, 30, 28, 20, 24, 26}));
}

TEST(Csr, NoRowsGiveOneZeroOffset) {
  EXPECT_EQ(count_rows(0, [](auto&&) {}), (std::vector<std::uint32_t>{0}));
}

}  // namespace
}  // namespace deformd
