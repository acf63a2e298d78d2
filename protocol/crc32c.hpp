#pragma once
// CRC-32C (Castagnoli, the iSCSI / ext4 / LevelDB checksum): polynomial 0x1EDC6F41 reflected,
// initial value and final XOR 0xFFFFFFFF. crc32c("123456789") == 0xE3069283.

#include <cstdint>
#include <string_view>

namespace deformd::protocol {

/// The CRC-32C of `bytes`, continuing from `crc` (the result of an earlier call over the bytes
/// before, or 0 to start): crc32c(b, crc32c(a)) == crc32c(a + b). Uses the SSE4.2 instruction
/// when the processor has it, else Boost.CRC's table; both give the same values.
std::uint32_t crc32c(std::string_view bytes, std::uint32_t crc = 0);

/// The table-driven (Boost.CRC) computation alone, for tests of the hardware path.
std::uint32_t crc32c_portable(std::string_view bytes, std::uint32_t crc = 0);

}  // namespace deformd::protocol
