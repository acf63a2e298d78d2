#pragma once
// Little-endian binary writing and reading for core's blob formats (the editor state of
// MeshEditor::save_state, the model cache of model_cache.hpp). Internal to core/.
//
// Arrays are copied as they are in memory, one memcpy each. The reader checks every length
// against the bytes left before anything is allocated, and throws std::invalid_argument,
// naming the blob and the field, for anything that does not fit: it is safe on any bytes.

#include <bit>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <stdexcept>
#include <string>
#include <string_view>
#include <type_traits>
#include <vector>

namespace deformd::byte_codec {

// The formats are little-endian and arrays are copied as the host holds them; a big-endian
// port would byte-swap in Writer and Reader.
static_assert(std::endian::native == std::endian::little,
              "core's blob formats assume a little-endian host");

/// Appends to a string. Reserve the total first: every put is then one memcpy.
class Writer {
 public:
  explicit Writer(std::string& out) : out_(out) {}

  /// One number (an arithmetic type: its bytes as held).
  template <typename T>
  void put(T value) {
    static_assert(std::is_arithmetic_v<T>);
    out_.append(reinterpret_cast<const char*>(&value), sizeof(T));
  }
  /// `count` elements as held. T: trivially copyable without padding.
  template <typename T>
  void put_array(const T* data, std::size_t count) {
    static_assert(std::is_trivially_copyable_v<T>);
    if (count != 0) out_.append(reinterpret_cast<const char*>(data), count * sizeof(T));
  }
  void put_bytes(std::string_view bytes) { out_.append(bytes); }

 private:
  std::string& out_;
};

/// Reads a blob front to back; every read checks the bytes left first. `blob` names the
/// format in error messages ("load_state", "decode_model").
class Reader {
 public:
  Reader(std::string_view bytes, const char* blob) : bytes_(bytes), blob_(blob) {}

  std::size_t left() const { return bytes_.size() - at_; }

  /// Throws std::invalid_argument "<blob>: <message> (at byte N)".
  [[noreturn]] void fail(const std::string& message) const {
    throw std::invalid_argument(std::string(blob_) + ": " + message + " (at byte " +
                                std::to_string(at_) + " of " + std::to_string(bytes_.size()) + ")");
  }

  /// Checks that `count` elements of `element_bytes` each are left; `what` names the field.
  void need(std::size_t count, std::size_t element_bytes, const char* what) const {
    if (element_bytes != 0 && count > left() / element_bytes) {
      fail(std::string(what) + ": " + std::to_string(count) + " x " +
           std::to_string(element_bytes) + " bytes, only " + std::to_string(left()) +
           " left (truncated or corrupt)");
    }
  }

  template <typename T>
  T get(const char* what) {
    static_assert(std::is_arithmetic_v<T>);
    need(1, sizeof(T), what);
    T value;
    std::memcpy(&value, bytes_.data() + at_, sizeof(T));
    at_ += sizeof(T);
    return value;
  }

  /// A byte that must be 0 or 1.
  bool get_flag(const char* what) {
    const auto value = get<std::uint8_t>(what);
    if (value > 1) fail(std::string(what) + ": " + std::to_string(value) + " is not 0 or 1");
    return value == 1;
  }

  /// A count of elements that follow, each at least `min_element_bytes`: read as CountT and
  /// checked against the bytes left, so that nothing is allocated for a count the blob cannot
  /// hold.
  template <typename CountT>
  std::size_t get_count(const char* what, std::size_t min_element_bytes) {
    const CountT count = get<CountT>(what);
    if constexpr (sizeof(CountT) > sizeof(std::size_t)) {
      if (count > SIZE_MAX) fail(std::string(what) + ": count too large");
    }
    need(static_cast<std::size_t>(count), min_element_bytes, what);
    return static_cast<std::size_t>(count);
  }

  /// Reads `count` elements into `out` (resized to count; checked before allocating).
  template <typename T>
  void get_array(std::vector<T>& out, std::size_t count, const char* what) {
    static_assert(std::is_trivially_copyable_v<T>);
    const char* data = take(count, sizeof(T), what);
    out.resize(count);
    if (count != 0) std::memcpy(out.data(), data, count * sizeof(T));
  }

  /// Skips `count` elements of `element_bytes`, returning where they start (to copy later).
  const char* take(std::size_t count, std::size_t element_bytes, const char* what) {
    need(count, element_bytes, what);
    const char* data = bytes_.data() + at_;
    at_ += count * element_bytes;
    return data;
  }

  /// The magic and the format version, which must be `version`.
  void expect_header(std::string_view magic, std::uint32_t version) {
    expect_header(magic, version, version);
  }

  /// The magic and the format version, which must be in [oldest, newest]; returns it.
  std::uint32_t expect_header(std::string_view magic, std::uint32_t oldest, std::uint32_t newest) {
    if (bytes_.size() < magic.size() || bytes_.substr(0, magic.size()) != magic) {
      fail("not a blob of this kind (bad magic)");
    }
    at_ = magic.size();
    const auto stored = get<std::uint32_t>("format version");
    if (stored < oldest || stored > newest) {
      fail("unsupported format version " + std::to_string(stored) + " (this build reads " +
           (oldest == newest ? std::to_string(newest)
                             : std::to_string(oldest) + " to " + std::to_string(newest)) +
           ")");
    }
    return stored;
  }

  void expect_end() const {
    if (left() != 0) fail(std::to_string(left()) + " bytes after the end of the data");
  }

 private:
  std::string_view bytes_;
  const char* blob_;
  std::size_t at_ = 0;
};

}  // namespace deformd::byte_codec
