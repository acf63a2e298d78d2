// read_count and read_number: the whole text or nothing, within the bounds.

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <limits>

#include "protocol/number_text.hpp"

namespace deformd::protocol {
namespace {

TEST(NumberText, CountsAreWholeDecimalIntegersWithinTheirBounds) {
  EXPECT_EQ(read_count("0", 0, 10), 0u);
  EXPECT_EQ(read_count("10", 0, 10), 10u);
  EXPECT_EQ(read_count("18446744073709551615", 0, UINT64_MAX), UINT64_MAX);
  for (const char* bad :
       {"", " 1", "1 ", "+1", "-1", "1.0", "1e3", "0x10", "11", "abc", "18446744073709551616"}) {
    SCOPED_TRACE(bad);
    EXPECT_FALSE(read_count(bad, 0, 10).has_value());
  }
  EXPECT_FALSE(read_count("18446744073709551616", 0, UINT64_MAX).has_value());
  EXPECT_FALSE(read_count("2", 3, 10).has_value());
}

TEST(NumberText, NumbersAreFiniteWithinTheirBounds) {
  EXPECT_EQ(read_number("1.5", 0, 2), 1.5);
  EXPECT_EQ(read_number("2e-3", 0, 2), 0.002);
  EXPECT_EQ(read_number("0", 0, 2), 0.0);
  EXPECT_FALSE(read_number("0", 0, 2, true).has_value());
  EXPECT_EQ(read_number("1e300", 0, std::numeric_limits<double>::infinity()), 1e300);
  for (const char* bad :
       {"", "nan", "inf", "-inf", "1e400", " 1", "1 ", "1,5", "2.5", "-0.1", "0x1p3"}) {
    SCOPED_TRACE(bad);
    EXPECT_FALSE(read_number(bad, 0, 2).has_value());
  }
}

TEST(NumberText, WholeNumbersInFullOthersShortestThatReadsBack) {
  EXPECT_EQ(number_text(10'000'000), "10000000");
  EXPECT_EQ(number_text(0), "0");
  EXPECT_EQ(number_text(1.5), "1.5");
  EXPECT_EQ(number_text(0.001), "0.001");
  for (const double value : {0.1, 1e-7, 2.5e300, 123456.789, double(std::uint64_t{1} << 50)}) {
    EXPECT_EQ(read_number(number_text(value), 0, std::numeric_limits<double>::infinity()), value)
        << number_text(value);
  }
}

}  // namespace
}  // namespace deformd::protocol
