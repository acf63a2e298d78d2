#include "protocol/crc32c.hpp"

#include <cstring>

#include <boost/crc.hpp>

namespace deformd::protocol {
namespace {

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
__attribute__((target("sse4.2"))) std::uint32_t crc32c_sse42(std::string_view bytes,
                                                             std::uint32_t crc) {
  std::uint64_t state = ~crc;
  const char* p = bytes.data();
  std::size_t n = bytes.size();
  for (; n >= 8; p += 8, n -= 8) {
    std::uint64_t word;
    std::memcpy(&word, p, 8);
    state = __builtin_ia32_crc32di(state, word);
  }
  auto small = static_cast<std::uint32_t>(state);
  for (; n > 0; ++p, --n) small = __builtin_ia32_crc32qi(small, static_cast<unsigned char>(*p));
  return ~small;
}

bool have_sse42() {
  static const bool have = __builtin_cpu_supports("sse4.2");
  return have;
}
#endif

}  // namespace

std::uint32_t crc32c_portable(std::string_view bytes, std::uint32_t crc) {
  // Boost takes the initial remainder unreflected: the previous result's complement, reflected.
  std::uint32_t remainder = ~crc, unreflected = 0;
  for (int bit = 0; bit < 32; ++bit) unreflected |= ((remainder >> bit) & 1u) << (31 - bit);
  boost::crc_optimal<32, 0x1EDC6F41, 0xFFFFFFFF, 0xFFFFFFFF, true, true> engine(unreflected);
  engine.process_bytes(bytes.data(), bytes.size());
  return engine.checksum();
}

std::uint32_t crc32c(std::string_view bytes, std::uint32_t crc) {
#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
  if (have_sse42()) return crc32c_sse42(bytes, crc);
#endif
  return crc32c_portable(bytes, crc);
}

}  // namespace deformd::protocol
