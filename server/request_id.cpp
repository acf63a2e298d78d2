#include "server/request_id.hpp"

#include <cstdint>
#include <cstdio>
#include <random>

namespace deformd::server {

bool acceptable_request_id(std::string_view id) {
  if (id.empty() || id.size() > 128) return false;
  for (const char c : id) {
    if (c < 0x21 || c > 0x7e) return false;
  }
  return true;
}

std::string request_id_for(std::string_view sent) {
  if (acceptable_request_id(sent)) return std::string(sent);
  thread_local std::mt19937_64 generator{(std::uint64_t{std::random_device{}()} << 32) ^
                                         std::random_device{}()};
  char hex[17];
  std::snprintf(hex, sizeof hex, "%016llx", static_cast<unsigned long long>(generator()));
  return hex;
}

}  // namespace deformd::server
