#include "server/context.hpp"

#include <cstdio>
#include <cstdlib>

#include <unistd.h>

namespace deformd::server {

void log_line(const std::string& line) {
  static std::mutex mutex;
  const std::string text = "deformd: " + line + "\n";
  std::lock_guard lock(mutex);
  std::fwrite(text.data(), 1, text.size(), stderr);
  std::fflush(stderr);
}

bool AddressCounts::try_acquire(const std::string& address, std::size_t limit) {
  std::lock_guard lock(mutex_);
  std::size_t& count = counts_[address];
  if (count >= limit) {
    if (count == 0) counts_.erase(address);
    return false;
  }
  ++count;
  return true;
}

void AddressCounts::release(const std::string& address) {
  std::lock_guard lock(mutex_);
  const auto it = counts_.find(address);
  if (it != counts_.end() && --it->second == 0) counts_.erase(it);
}

void ServerContext::track(const std::shared_ptr<Closable>& connection) {
  std::lock_guard lock(connections_mutex_);
  std::erase_if(connections_, [](const std::weak_ptr<Closable>& c) { return c.expired(); });
  connections_.push_back(connection);
}

std::string default_instance_name(const ServerOptions& options) {
  if (!options.instance_name.empty()) return options.instance_name;
  char host[256] = {};
  if (::gethostname(host, sizeof host - 1) != 0 || !*host) std::snprintf(host, sizeof host, "host");
  return std::string(host) + "-" + std::to_string(::getpid());
}

TokenSources token_sources(const ServerOptions& options) {
  const auto env = [](const char* name) {
    const char* value = std::getenv(name);
    return std::string(value ? value : "");
  };
  return {options.token_file, env("DEFORMD_TOKEN"), env("DEFORMD_READ_TOKEN")};
}

std::vector<std::shared_ptr<Closable>> ServerContext::live_connections() {
  std::vector<std::shared_ptr<Closable>> live;
  std::lock_guard lock(connections_mutex_);
  for (const auto& weak : connections_) {
    if (auto c = weak.lock()) live.push_back(std::move(c));
  }
  return live;
}

void ServerContext::close_all(bool hard) {
  for (const auto& c : live_connections()) c->close_for_shutdown(hard);
}

void ServerContext::recheck_access_all() {
  for (const auto& c : live_connections()) c->recheck_access();
}

SnapshotPolicy ServerContext::snapshot_policy() const {
  SnapshotPolicy policy;
  policy.commands = options.snapshot_commands;
  policy.bytes = options.snapshot_bytes;
  policy.apply_seconds = options.snapshot_seconds;
  return policy;
}

std::shared_ptr<MeshStore> ServerContext::make_store(StoredMesh meta) const {
  if (!storage || storage->shared()) return nullptr;
  return storage->open(std::move(meta), snapshot_policy(), 0);
}

}  // namespace deformd::server
