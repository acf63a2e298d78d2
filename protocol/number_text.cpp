#include "protocol/number_text.hpp"

#include <charconv>
#include <cmath>
#include <cstdio>

namespace deformd::protocol {

std::optional<std::uint64_t> read_count(std::string_view text, std::uint64_t minimum,
                                        std::uint64_t maximum) {
  std::uint64_t value = 0;
  const char* end = text.data() + text.size();
  const auto [ptr, ec] = std::from_chars(text.data(), end, value);
  if (text.empty() || ec != std::errc() || ptr != end) return std::nullopt;
  if (value < minimum || value > maximum) return std::nullopt;
  return value;
}

std::optional<double> read_number(std::string_view text, double minimum, double maximum,
                                  bool exclusive_minimum) {
  double value = 0;
  const char* end = text.data() + text.size();
  const auto [ptr, ec] = std::from_chars(text.data(), end, value);
  if (text.empty() || ec != std::errc() || ptr != end || !std::isfinite(value)) {
    return std::nullopt;
  }
  const bool above = exclusive_minimum ? value > minimum : value >= minimum;
  if (!above || !(value <= maximum)) return std::nullopt;
  return value;
}

std::string number_text(double value) {
  char text[32];
  if (value == std::floor(value) && std::fabs(value) < 1e15) {
    std::snprintf(text, sizeof text, "%.0f", value);
    return text;
  }
  const auto result = std::to_chars(text, text + sizeof text, value);
  return std::string(text, result.ptr);
}

}  // namespace deformd::protocol
