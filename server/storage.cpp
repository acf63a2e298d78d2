#include "server/storage.hpp"

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <random>

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include "protocol/crc32c.hpp"

namespace deformd::server {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr char frame_magic[8] = {'D', 'E', 'F', 'O', 'R', 'M', 'D', '\0'};
constexpr std::size_t frame_header_bytes = 8 + 4 + 4 + 8 + 4;

[[noreturn]] void fail(const std::string& what, const fs::path& path, int error) {
  throw StorageError(what + " " + path.string() + ": " + std::strerror(error));
}

void put_u32(std::string& out, std::uint32_t v) {
  for (int i = 0; i < 4; ++i) out.push_back(static_cast<char>((v >> (8 * i)) & 0xff));
}
void put_u64(std::string& out, std::uint64_t v) {
  for (int i = 0; i < 8; ++i) out.push_back(static_cast<char>((v >> (8 * i)) & 0xff));
}
std::uint64_t get_le(std::string_view bytes, std::size_t at, int n) {
  std::uint64_t v = 0;
  for (int i = n - 1; i >= 0; --i) v = (v << 8) | static_cast<unsigned char>(bytes[at + i]);
  return v;
}

/// write(2) all of `bytes`, retrying short writes and EINTR.
void write_all(int fd, std::string_view bytes, const fs::path& path) {
  while (!bytes.empty()) {
    const ssize_t n = ::write(fd, bytes.data(), bytes.size());
    if (n < 0) {
      if (errno == EINTR) continue;
      fail("cannot write", path, errno);
    }
    bytes.remove_prefix(static_cast<std::size_t>(n));
  }
}

std::string hex_name(const std::string& prefix, std::uint64_t revision, const char* suffix) {
  char text[64];
  std::snprintf(text, sizeof text, "%s%020llu%s", prefix.c_str(),
                static_cast<unsigned long long>(revision), suffix);
  return text;
}

/// The revision in a name like "log-00000000000000000042.jsonl", or nullopt.
std::optional<std::uint64_t> revision_in(const std::string& name, std::string_view prefix,
                                         std::string_view suffix) {
  if (name.size() != prefix.size() + 20 + suffix.size()) return std::nullopt;
  if (name.compare(0, prefix.size(), prefix) != 0) return std::nullopt;
  if (name.compare(name.size() - suffix.size(), suffix.size(), suffix) != 0) return std::nullopt;
  std::uint64_t value = 0;
  for (std::size_t i = prefix.size(); i < prefix.size() + 20; ++i) {
    if (name[i] < '0' || name[i] > '9') return std::nullopt;
    const std::uint64_t digit = static_cast<std::uint64_t>(name[i] - '0');
    if (value > (UINT64_MAX - digit) / 10) return std::nullopt;
    value = value * 10 + digit;
  }
  return value;
}

std::string time_tag() {
  const auto now = std::chrono::system_clock::now().time_since_epoch();
  static std::mt19937 rng{std::random_device{}()};
  char text[64];
  std::snprintf(
      text, sizeof text, "%lld-%04x",
      static_cast<long long>(std::chrono::duration_cast<std::chrono::seconds>(now).count()),
      static_cast<unsigned>(rng() & 0xffff));
  return text;
}

void fsync_fd(int fd, const fs::path& path) {
  if (::fsync(fd) != 0) fail("cannot fsync", path, errno);
}

void rename_durably(const fs::path& from, const fs::path& to, const StorageFaults& faults) {
  faults.check(to);
  if (::rename(from.c_str(), to.c_str()) != 0) fail("cannot rename to", to, errno);
  fsync_directory(to.parent_path());
}

}  // namespace

void StorageFaults::check(const fs::path& file) const {
  if (path.empty()) return;
  struct stat st;
  if (::stat(path.c_str(), &st) == 0) {
    throw StorageError("cannot write " + file.string() + ": " + std::strerror(ENOSPC) +
                       " (test fault)");
  }
}

std::string frame_file(std::string_view kind, std::uint32_t version, std::string_view payload) {
  std::string out;
  out.reserve(frame_header_bytes + payload.size());
  out.append(frame_magic, 8);
  out.append(kind.substr(0, 4));
  out.append(4 - std::min<std::size_t>(4, kind.size()), ' ');
  put_u32(out, version);
  put_u64(out, payload.size());
  put_u32(out, protocol::crc32c(payload));
  out.append(payload);
  return out;
}

std::optional<std::string_view> unframe_file(std::string_view bytes, std::string_view kind,
                                             std::uint32_t version, std::string* why) {
  auto refuse = [&](std::string text) -> std::optional<std::string_view> {
    if (why) *why = std::move(text);
    return std::nullopt;
  };
  if (bytes.size() < frame_header_bytes) return refuse("truncated header");
  if (bytes.substr(0, 8) != std::string_view(frame_magic, 8)) return refuse("not a deformd file");
  if (bytes.substr(8, 4) != kind) return refuse("a file of another kind");
  const auto stored_version = static_cast<std::uint32_t>(get_le(bytes, 12, 4));
  if (stored_version != version) {
    return refuse("format version " + std::to_string(stored_version) + ", expected " +
                  std::to_string(version));
  }
  const std::uint64_t length = get_le(bytes, 16, 8);
  if (length != bytes.size() - frame_header_bytes) {
    return refuse("length " + std::to_string(length) + " does not match the file (" +
                  std::to_string(bytes.size() - frame_header_bytes) + " bytes of payload)");
  }
  const std::string_view payload = bytes.substr(frame_header_bytes);
  if (protocol::crc32c(payload) != static_cast<std::uint32_t>(get_le(bytes, 24, 4))) {
    return refuse("checksum mismatch");
  }
  return payload;
}

std::string read_whole_file(const fs::path& path, std::size_t max_bytes) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) fail("cannot open", path, errno);
  FileHandle handle(fd, path);
  struct stat st;
  if (::fstat(fd, &st) != 0) fail("cannot stat", path, errno);
  if (static_cast<std::uint64_t>(st.st_size) > max_bytes) {
    throw StorageError(path.string() + ": " + std::to_string(st.st_size) + " bytes, over " +
                       std::to_string(max_bytes));
  }
  std::string bytes(static_cast<std::size_t>(st.st_size), '\0');
  std::size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::read(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      fail("cannot read", path, errno);
    }
    if (n == 0) break;
    done += static_cast<std::size_t>(n);
  }
  bytes.resize(done);
  return bytes;
}

void fsync_directory(const fs::path& dir) {
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) fail("cannot open directory", dir, errno);
  FileHandle handle(fd, dir);
  fsync_fd(fd, dir);
}

void write_file_durably(const fs::path& path, std::string_view bytes, const StorageFaults& faults) {
  const fs::path temporary = path.string() + ".tmp-" + time_tag();
  faults.check(path);
  const int fd = ::open(temporary.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) fail("cannot create", temporary, errno);
  try {
    FileHandle handle(fd, temporary);
    write_all(fd, bytes, temporary);
    fsync_fd(fd, temporary);
  } catch (...) {
    ::unlink(temporary.c_str());
    throw;
  }
  try {
    rename_durably(temporary, path, faults);
  } catch (...) {
    ::unlink(temporary.c_str());
    throw;
  }
}

std::string StoredMesh::model_key() const {
  std::string key = source + ":" + std::to_string(mesh_crc32c) + ":" + std::to_string(mesh_bytes);
  auto sorted = options;  // meta.json keeps them by name
  std::sort(sorted.begin(), sorted.end());
  for (const auto& [name, value] : sorted) key += "&" + name + "=" + value;
  return key;
}

std::string segment_name(std::uint64_t revision) {
  return hex_name("log-", revision, ".jsonl");
}
std::string snapshot_name(std::uint64_t revision) {
  return hex_name("snapshot-", revision, ".bin");
}

DataDir::DataDir(fs::path root, StorageFaults faults)
    : root_(std::move(root)), faults_(std::move(faults)) {
  std::error_code ec;
  fs::create_directories(root_ / "meshes", ec);
  if (ec)
    throw StorageError("--data-dir " + root_.string() + ": cannot create it: " + ec.message());
  root_ = fs::canonical(root_, ec);
  if (ec) throw StorageError("--data-dir: " + ec.message());
  // Writable? A probe file, written durably and removed.
  const fs::path probe = root_ / ".write-probe";
  try {
    write_file_durably(probe, "probe\n", StorageFaults{});
  } catch (const StorageError& e) {
    throw StorageError(std::string("--data-dir ") + root_.string() +
                       " is not writable: " + e.what());
  }
  fs::remove(probe, ec);
  remove_leftovers();
}

void DataDir::remove_leftovers() const {
  // A crash can leave half-made files behind: an upload's directory before its rename
  // (.new-ID-TIME), a removal's after its rename (.deleted-ID-TIME), a whole file's temporary
  // (NAME.tmp-TIME). None of them was acknowledged; they are removed.
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(root_ / "meshes", ec)) {
    const std::string name = entry.path().filename().string();
    if (name.rfind(".new-", 0) == 0 || name.rfind(".deleted-", 0) == 0) {
      fs::remove_all(entry.path(), ec);
      continue;
    }
    if (name.empty() || name.front() == '.' || !entry.is_directory(ec)) continue;
    for (const auto& file : fs::directory_iterator(entry.path(), ec)) {
      if (file.path().filename().string().find(".tmp-") != std::string::npos) {
        fs::remove(file.path(), ec);
      }
    }
  }
}

fs::path DataDir::mesh_dir(const std::string& id) const {
  return root_ / "meshes" / id;
}

std::vector<std::string> DataDir::stored_ids() const {
  std::vector<std::string> ids;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(root_ / "meshes", ec)) {
    const std::string name = entry.path().filename().string();
    if (name.empty() || name.front() == '.') continue;
    if (fs::is_regular_file(entry.path() / "meta.json", ec)) ids.push_back(name);
  }
  std::sort(ids.begin(), ids.end());
  return ids;
}

std::string stored_mesh_json(const StoredMesh& meta) {
  json options = json::object();
  for (const auto& [name, value] : meta.options) options[name] = value;
  char fingerprint[32];
  std::snprintf(fingerprint, sizeof fingerprint, "%016llx",
                static_cast<unsigned long long>(meta.fingerprint));
  const json j{{"format_version", 1},
               {"id", meta.id},
               {"source", meta.source},
               {"format", meta.format},
               {"mesh_path", meta.mesh_path},
               {"mesh_crc32c", meta.mesh_crc32c},
               {"mesh_bytes", meta.mesh_bytes},
               {"fingerprint", fingerprint},
               {"vertices", meta.vertices},
               {"faces", meta.faces},
               {"options", options}};
  return j.dump(2) + "\n";
}

StoredMesh parse_stored_mesh(std::string_view text, const std::string& id) {
  const json j = json::parse(text);
  StoredMesh meta;
  meta.id = j.at("id").get<std::string>();
  meta.source = j.at("source").get<std::string>();
  meta.format = j.at("format").get<std::string>();
  meta.mesh_path = j.value("mesh_path", std::string());
  meta.mesh_crc32c = j.at("mesh_crc32c").get<std::uint32_t>();
  meta.mesh_bytes = j.at("mesh_bytes").get<std::uint64_t>();
  meta.fingerprint = std::stoull(j.at("fingerprint").get<std::string>(), nullptr, 16);
  meta.vertices = j.at("vertices").get<std::uint64_t>();
  meta.faces = j.at("faces").get<std::uint64_t>();
  for (const auto& [name, value] : j.at("options").items()) {
    meta.options.emplace_back(name, value.get<std::string>());
  }
  if (meta.id != id) throw std::runtime_error("its id is " + meta.id);
  return meta;
}

StoredMesh DataDir::read_meta(const std::string& id) const {
  const fs::path path = mesh_dir(id) / "meta.json";
  const std::string text = read_whole_file(path, 1 << 20);
  try {
    return parse_stored_mesh(text, id);
  } catch (const std::exception& e) {
    throw StorageError(path.string() + ": " + e.what());
  }
}

void DataDir::create_mesh(const StoredMesh& meta, std::string_view upload_bytes) const {
  const fs::path final_dir = mesh_dir(meta.id);
  const fs::path temporary = root_ / "meshes" / (".new-" + meta.id + "-" + time_tag());
  std::error_code ec;
  faults_.check(final_dir);
  if (!fs::create_directory(temporary, ec)) {
    throw StorageError("cannot create " + temporary.string() + ": " + ec.message());
  }
  try {
    write_file_durably(temporary / "meta.json", stored_mesh_json(meta), faults_);
    if (!upload_bytes.empty()) {
      write_file_durably(temporary / ("mesh." + meta.format), upload_bytes, faults_);
    }
    write_file_durably(temporary / segment_name(0), "", faults_);
    rename_durably(temporary, final_dir, faults_);
  } catch (...) {
    fs::remove_all(temporary, ec);
    throw;
  }
}

void DataDir::remove_mesh(const std::string& id) const {
  const fs::path dir = mesh_dir(id);
  const fs::path gone = root_ / "meshes" / (".deleted-" + id + "-" + time_tag());
  if (::rename(dir.c_str(), gone.c_str()) != 0) {
    if (errno == ENOENT) return;
    fail("cannot remove", dir, errno);
  }
  fsync_directory(root_ / "meshes");
  std::error_code ec;
  fs::remove_all(gone, ec);
  if (ec) throw StorageError("cannot remove " + gone.string() + ": " + ec.message());
}

fs::path DataDir::set_aside_mesh(const std::string& id, const std::string& why) const {
  const fs::path aside = root_ / "meshes" / (".aside-" + id + "-" + time_tag());
  if (::rename(mesh_dir(id).c_str(), aside.c_str()) != 0)
    fail("cannot move aside", mesh_dir(id), errno);
  fsync_directory(root_ / "meshes");
  std::FILE* note = std::fopen((aside / "ASIDE.txt").c_str(), "w");
  if (note) {
    std::fprintf(note, "%s\n", why.c_str());
    std::fclose(note);
  }
  return aside;
}

fs::path DataDir::set_aside_file(const std::string& id, const std::string& name) const {
  const fs::path dir = mesh_dir(id);
  std::error_code ec;
  fs::create_directories(dir / "aside", ec);
  if (ec) throw StorageError("cannot create " + (dir / "aside").string() + ": " + ec.message());
  const fs::path to = dir / "aside" / (name + "." + time_tag());
  rename_durably(dir / name, to, faults_);
  fsync_directory(dir);
  return to;
}

MeshFiles DataDir::list_files(const std::string& id) const {
  MeshFiles files;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(mesh_dir(id), ec)) {
    const std::string name = entry.path().filename().string();
    if (auto r = revision_in(name, "log-", ".jsonl")) files.segments.push_back(*r);
    if (auto r = revision_in(name, "snapshot-", ".bin")) files.snapshots.push_back(*r);
  }
  std::sort(files.segments.begin(), files.segments.end());
  std::sort(files.snapshots.begin(), files.snapshots.end());
  return files;
}

FileHandle::~FileHandle() {
  if (fd_ >= 0) ::close(fd_);
}

namespace {

std::shared_ptr<FileHandle> open_segment(const fs::path& path, std::uint64_t size) {
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_CLOEXEC, 0644);
  if (fd < 0) fail("cannot open", path, errno);
  auto file = std::make_shared<FileHandle>(fd, path);
  if (::lseek(fd, static_cast<off_t>(size), SEEK_SET) < 0) fail("cannot seek in", path, errno);
  return file;
}

}  // namespace

SegmentLog::SegmentLog(fs::path dir, std::uint64_t segment, std::uint64_t size,
                       const StorageFaults& faults)
    : dir_(std::move(dir)), faults_(faults), segment_(segment), written_(size), durable_(size) {
  file_ = open_segment(dir_ / segment_name(segment), size);
}

std::uint64_t SegmentLog::append(std::uint64_t, std::string_view record) {
  std::lock_guard lock(mutex_);
  try {
    if (failed_)
      throw StorageError("the command log " + file_->path().string() + " failed earlier");
    faults_.check(file_->path());
    write_all(file_->fd(), record, file_->path());
    written_ += record.size();
    return generation_;
  } catch (const StorageError&) {
    failed_ = true;
    throw;
  }
}

std::uint64_t SegmentLog::generation() const {
  std::lock_guard lock(mutex_);
  return generation_;
}

bool SegmentLog::sync() {
  std::shared_ptr<FileHandle> file;
  std::uint64_t upto;
  {
    std::lock_guard lock(mutex_);
    if (failed_) return false;
    if (durable_ == written_) return true;
    file = file_;
    upto = written_;
  }
  bool ok = true;
  try {
    faults_.check(file->path());
    if (::fdatasync(file->fd()) != 0) fail("cannot fdatasync", file->path(), errno);
  } catch (const StorageError&) {
    ok = false;
  }
  std::lock_guard lock(mutex_);
  if (!ok) {
    failed_ = true;
    return false;
  }
  if (file == file_ && upto > durable_) durable_ = upto;
  return !failed_;
}

void SegmentLog::start_segment(std::uint64_t revision) {
  std::lock_guard lock(mutex_);
  if (failed_) throw StorageError("the command log failed earlier");
  if (durable_ != written_) {
    try {
      faults_.check(file_->path());
      if (::fdatasync(file_->fd()) != 0) fail("cannot fdatasync", file_->path(), errno);
    } catch (const StorageError&) {
      failed_ = true;  // what was appended may not be durable
      throw;
    }
    durable_ = written_;
  }
  const fs::path path = dir_ / segment_name(revision);
  faults_.check(path);
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) fail("cannot create", path, errno);
  auto file = std::make_shared<FileHandle>(fd, path);
  fsync_directory(dir_);
  file_ = std::move(file);
  segment_ = revision;
  written_ = durable_ = 0;
}

void SegmentLog::rollback() {
  std::lock_guard lock(mutex_);
  faults_.check(file_->path());
  if (::ftruncate(file_->fd(), static_cast<off_t>(durable_)) != 0 ||
      ::lseek(file_->fd(), static_cast<off_t>(durable_), SEEK_SET) < 0 ||
      ::fdatasync(file_->fd()) != 0) {
    fail("cannot cut back", file_->path(), errno);
  }
  written_ = durable_;
  ++generation_;
  failed_ = false;
}

std::uint64_t SegmentLog::segment() const {
  std::lock_guard lock(mutex_);
  return segment_;
}
std::uint64_t SegmentLog::durable_size() const {
  std::lock_guard lock(mutex_);
  return durable_;
}
std::uint64_t SegmentLog::written_size() const {
  std::lock_guard lock(mutex_);
  return written_;
}

Journal::Journal() : thread_([this] { run(); }) {}

Journal::~Journal() {
  stop();
}

void Journal::stop() {
  {
    std::lock_guard lock(mutex_);
    if (stopping_) return;
    stopping_ = true;
  }
  wake_.notify_all();
  thread_.join();
}

void Journal::commit(std::shared_ptr<CommandLog> log, std::uint64_t generation,
                     std::function<void(bool)> done) {
  Item item{std::move(log), generation, std::move(done)};
  {
    std::lock_guard lock(mutex_);
    if (!stopping_) {
      queue_.push_back(std::move(item));
      wake_.notify_one();
      return;
    }
  }
  std::deque<Item> now;
  now.push_back(std::move(item));
  run_batch(now);
}

void Journal::then(std::function<void()> done) {
  commit(nullptr, 0, [done = std::move(done)](bool) { done(); });
}

std::size_t Journal::pending() const {
  std::lock_guard lock(mutex_);
  return queue_.size();
}

void Journal::run() {
  for (;;) {
    std::deque<Item> batch;
    {
      std::unique_lock lock(mutex_);
      wake_.wait(lock, [&] { return stopping_ || !queue_.empty(); });
      if (queue_.empty() && stopping_) return;
      batch.swap(queue_);
    }
    run_batch(batch);
  }
}

void Journal::run_batch(std::deque<Item>& batch) {
  {
    // One fdatasync per log in the batch, then everything in order.
    std::vector<std::pair<CommandLog*, bool>> synced;
    for (const Item& item : batch) {
      if (!item.log) continue;
      const bool seen = std::any_of(synced.begin(), synced.end(),
                                    [&](const auto& s) { return s.first == item.log.get(); });
      if (!seen) {
        synced.emplace_back(item.log.get(), item.log->sync());
        syncs_.fetch_add(1);
      }
    }
    for (Item& item : batch) {
      bool stored = true;
      if (item.log) {
        for (const auto& [log, ok] : synced) {
          if (log == item.log.get()) stored = ok;
        }
        stored = stored && item.log->generation() == item.generation;
      }
      try {
        item.done(stored);
      } catch (...) {
        // A callback that throws must not stop the journal; its caller logs what it needs.
      }
    }
  }
}

}  // namespace deformd::server
