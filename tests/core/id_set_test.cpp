#include "core/id_set.hpp"

#include <gtest/gtest.h>

#include <random>
#include <set>
#include <stdexcept>
#include <vector>

namespace deformd {
namespace {

std::vector<std::uint32_t> as_vector(const std::set<std::uint32_t>& s) {
  return {s.begin(), s.end()};
}

TEST(IdSet, UnionOfListsAscendingLikeAnOrderedSet) {
  std::mt19937 random(7);
  IdSet set;
  // Few ids of a large bound (sorted), many (the marks scanned), bounds that change between uses.
  for (const auto& [bound, lists, length] :
       {std::tuple{100000u, 3, 40}, std::tuple{1000u, 20, 200}, std::tuple{1000u, 1, 5},
        std::tuple{50u, 30, 50}, std::tuple{100000u, 64, 2500}}) {
    SCOPED_TRACE("bound " + std::to_string(bound));
    set.reset(bound);
    std::set<std::uint32_t> oracle;
    std::uniform_int_distribution<std::uint32_t> id(0, bound - 1);
    for (int l = 0; l < lists; ++l) {
      std::vector<std::uint32_t> ids(static_cast<std::size_t>(length));
      for (auto& v : ids) v = id(random);
      if (l % 2 == 0) std::sort(ids.begin(), ids.end());
      set.add(ids);
      oracle.insert(ids.begin(), ids.end());
      EXPECT_EQ(set.size(), oracle.size());
      if (l % 3 == 0) {
        EXPECT_EQ(set.sorted(), as_vector(oracle));
      }
    }
    EXPECT_EQ(set.sorted(), as_vector(oracle));
    EXPECT_FALSE(set.all());
  }
}

TEST(IdSet, ResetEmptiesAndAllCoversTheBound) {
  IdSet set;
  set.reset(10);
  const std::vector<std::uint32_t> some{9, 3, 3, 0};
  set.add(some);
  EXPECT_EQ(set.sorted(), (std::vector<std::uint32_t>{0, 3, 9}));
  set.reset(10);
  EXPECT_EQ(set.size(), 0u);
  EXPECT_TRUE(set.sorted().empty());
  set.add(std::vector<std::uint32_t>{4});
  set.add_all();
  set.add(std::vector<std::uint32_t>{5});
  EXPECT_TRUE(set.all());
  EXPECT_EQ(set.size(), 10u);
  EXPECT_EQ(set.sorted(), (std::vector<std::uint32_t>{0, 1, 2, 3, 4, 5, 6, 7, 8, 9}));
  // After all(), a reset starts empty again.
  set.reset(10);
  set.add(std::vector<std::uint32_t>{2});
  EXPECT_EQ(set.sorted(), (std::vector<std::uint32_t>{2}));
}

TEST(IdSet, IdsAtOrOverTheBoundAreRefused) {
  IdSet set;
  set.reset(4);
  EXPECT_THROW(set.add(std::vector<std::uint32_t>{1, 4}), std::out_of_range);
  set.reset(0);
  EXPECT_THROW(set.add(std::vector<std::uint32_t>{0}), std::out_of_range);
}

}  // namespace
}  // namespace deformd
