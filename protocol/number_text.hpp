#pragma once
// Numbers given as text on a command line or in a query string (`--max-meshes 32`,
// `?radius-factor=1.5`): the one reader the model options and the server's flags share.

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

namespace deformd::protocol {

/// The whole of `text` as an unsigned decimal integer (no sign, no spaces, no exponent) in
/// [minimum, maximum]; nullopt otherwise. Never throws.
std::optional<std::uint64_t> read_count(std::string_view text, std::uint64_t minimum,
                                        std::uint64_t maximum);

/// The whole of `text` as a finite number (std::from_chars' general format: "1.5", "2e-3") of
/// at least `minimum` (more than it when `exclusive_minimum`) and at most `maximum`; nullopt
/// otherwise (NaN and infinities included). Never throws.
std::optional<double> read_number(std::string_view text, double minimum, double maximum,
                                  bool exclusive_minimum = false);

/// `value` as help and messages show it: a whole number in full ("10000000", not "1e+07"),
/// anything else as the shortest text that reads back as it ("1.5", "0.001"). Throws only
/// std::bad_alloc.
std::string number_text(double value);

}  // namespace deformd::protocol
