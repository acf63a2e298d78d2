// Test helper: gzip data decoded by the system's `gzip -dc` (an independent decoder; gzip is
// an essential package on Debian). Throws std::runtime_error when gzip refuses the data.
#pragma once

#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <stdexcept>
#include <string>

namespace deformd::test {

inline std::string gunzip_with_system_gzip(const std::string& compressed) {
  char path[] = "/tmp/deformd-gzip-XXXXXX";
  const int fd = mkstemp(path);
  if (fd < 0) throw std::runtime_error("mkstemp failed");
  close(fd);
  std::ofstream(path, std::ios::binary) << compressed;
  FILE* pipe = popen(("gzip -dc < " + std::string(path)).c_str(), "r");
  if (!pipe) throw std::runtime_error("popen failed");
  std::string out;
  char buffer[65536];
  std::size_t n;
  while ((n = fread(buffer, 1, sizeof buffer, pipe)) > 0) out.append(buffer, n);
  const int status = pclose(pipe);
  std::remove(path);
  if (status != 0) throw std::runtime_error("gzip -dc failed: " + std::to_string(status));
  return out;
}

}  // namespace deformd::test
