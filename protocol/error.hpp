#pragma once
// Errors on the wire: a stable code a client can switch on, and a message for people.

#include <string>
#include <string_view>
#include <utility>
#include <variant>

namespace deformd::protocol {

/// The stable error codes. Clients switch on these; never rename one.
namespace error_code {
inline constexpr std::string_view bad_json = "bad_json";          ///< not JSON, or not an object
inline constexpr std::string_view unknown_op = "unknown_op";      ///< "op" missing or not known
inline constexpr std::string_view bad_argument = "bad_argument";  ///< a field is wrong or unknown
inline constexpr std::string_view unknown_mesh = "unknown_mesh";
inline constexpr std::string_view unknown_control_point = "unknown_control_point";
inline constexpr std::string_view too_large = "too_large";  ///< over a documented limit
inline constexpr std::string_view busy = "busy";
inline constexpr std::string_view nothing_to_undo = "nothing_to_undo";
inline constexpr std::string_view nothing_to_redo = "nothing_to_redo";
inline constexpr std::string_view internal = "internal";
inline constexpr std::string_view unauthorized = "unauthorized";  ///< no token, or not a valid one
inline constexpr std::string_view forbidden = "forbidden";  ///< the token's role, Origin or Host refused
}  // namespace error_code

/// code: one of error_code; message: names the field and what was expected.
struct Error {
  std::string code;
  std::string message;
};

inline Error make_error(std::string_view code, std::string message) {
  return Error{std::string(code), std::move(message)};
}

/// A value or an Error. value() and error() have the pre-condition ok() resp. !ok()
/// (std::bad_variant_access otherwise: a programming error, never a wire-data error).
template <class T>
class Result {
 public:
  Result(T value) : content_(std::move(value)) {}
  Result(Error error) : content_(std::move(error)) {}

  bool ok() const { return content_.index() == 0; }
  explicit operator bool() const { return ok(); }

  T& value() & { return std::get<0>(content_); }
  const T& value() const& { return std::get<0>(content_); }
  T&& value() && { return std::get<0>(std::move(content_)); }
  const Error& error() const { return std::get<1>(content_); }

 private:
  std::variant<T, Error> content_;
};

}  // namespace deformd::protocol
