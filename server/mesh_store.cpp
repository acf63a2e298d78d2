#include "server/mesh_store.hpp"

#include <cerrno>
#include <cstring>
#include <stdexcept>

#include <fcntl.h>
#include <unistd.h>

#include "core/model_cache.hpp"
#include "protocol/crc32c.hpp"
#include "protocol/log_record.hpp"
#include "server/demo_meshes.hpp"

namespace deformd::server {
namespace {

namespace fs = std::filesystem;

constexpr std::string_view model_kind = "MODL";
constexpr std::uint32_t model_version = 1;
constexpr std::string_view snapshot_kind = "SNAP";
constexpr std::uint32_t snapshot_version = 1;

void put_u64(std::string& out, std::uint64_t v) {
  for (int i = 0; i < 8; ++i) out.push_back(static_cast<char>((v >> (8 * i)) & 0xff));
}
std::uint64_t get_u64(std::string_view bytes) {
  std::uint64_t v = 0;
  for (int i = 7; i >= 0; --i) v = (v << 8) | static_cast<unsigned char>(bytes[i]);
  return v;
}

/// Cuts `path` to `size` bytes, durably.
void truncate_file(const fs::path& path, std::uint64_t size, const StorageFaults& faults) {
  faults.check(path);
  const int fd = ::open(path.c_str(), O_WRONLY | O_CLOEXEC);
  if (fd < 0) throw StorageError("cannot open " + path.string() + ": " + std::strerror(errno));
  FileHandle handle(fd, path);
  if (::ftruncate(fd, static_cast<off_t>(size)) != 0 || ::fsync(fd) != 0) {
    throw StorageError("cannot cut " + path.string() + ": " + std::strerror(errno));
  }
}

}  // namespace

std::uint64_t MeshStore::append(std::uint64_t revision, const Command& command,
                                std::optional<std::string_view> author, bool kept_region,
                                double apply_seconds) {
  const std::string record = protocol::encode_log_record(revision, command, author, kept_region);
  const std::uint64_t generation = log_->append(revision, record);
  ++commands_since_;
  bytes_since_ += record.size();
  seconds_since_ += apply_seconds;
  return generation;
}

bool MeshStore::snapshot_due() const {
  if (writing_.load()) return false;
  const double since_last =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - begun_).count();
  if (since_last < min_gap_seconds_.load()) return false;
  return commands_since_ >= policy_.commands || bytes_since_ >= policy_.bytes ||
         seconds_since_ >= policy_.apply_seconds;
}

void MeshStore::begin_snapshot(std::uint64_t revision) {
  commands_since_ = bytes_since_ = 0;
  seconds_since_ = 0;
  start_log_after(revision);
  begun_ = std::chrono::steady_clock::now();
  writing_ = true;
}

void MeshStore::snapshot_written(double seconds) {
  min_gap_seconds_ = policy_.write_share > 0 ? seconds / policy_.write_share : 0;
  writing_ = false;
}

void MeshStore::reset_counts(std::size_t replayed) {
  commands_since_ = replayed;
  bytes_since_ = 0;
  seconds_since_ = 0;
}

std::string replay_record(MeshEditor& editor, const protocol::Result<protocol::LogRecord>& record,
                          RecoveryReport& report) {
  if (!record.ok()) return record.error().message;
  if (record.value().revision != editor.revision() + 1) {
    return "revision " + std::to_string(record.value().revision) + " after " +
           std::to_string(editor.revision());
  }
  try {
    editor.apply(record.value().command, record.value().author,
                 record.value().kept_region ? KeptRegions::taken : KeptRegions::ignored);
  } catch (const std::exception& e) {
    return std::string("it does not apply: ") + e.what();
  }
  ++report.replayed;
  return "";
}

Mesh load_demo_mesh(const StoredMesh& meta) {
  for (auto& demo : demo_meshes()) {
    if (demo.id == meta.id) return std::move(demo.mesh);
  }
  throw std::runtime_error("no demo mesh " + meta.id + " in this build");
}

Mesh read_stored_mesh(const StoredMesh& meta, const std::string& bytes, const std::string& name,
                      const MeshLimits& limits) {
  if (bytes.size() != meta.mesh_bytes || protocol::crc32c(bytes) != meta.mesh_crc32c) {
    throw std::runtime_error(name +
                             " is not the file the mesh was stored from (its size "
                             "or CRC-32C differs)");
  }
  const auto format = parse_mesh_format(meta.format);
  if (!format) throw std::runtime_error("unknown mesh format " + meta.format);
  return read_mesh(bytes, *format, name, limits);
}

DirMeshStore::DirMeshStore(const DataDir& dir, StoredMesh meta, SnapshotPolicy policy)
    : MeshStore(std::move(meta), policy), dir_(dir) {}

std::string encode_model_cache(const StoredMesh& meta, const DeformationModel& model) {
  const std::string key = meta.model_key();
  std::string payload;
  put_u64(payload, key.size());
  payload += key;
  payload += encode_model(model);
  return frame_file(model_kind, model_version, payload);
}

std::optional<DeformationModel> decode_model_cache(const StoredMesh& meta, std::string_view bytes,
                                                   std::string* why) {
  try {
    const auto payload = unframe_file(bytes, model_kind, model_version, why);
    if (!payload) return std::nullopt;
    if (payload->size() < 8) {
      *why = "truncated key";
      return std::nullopt;
    }
    const std::uint64_t key_length = get_u64(*payload);
    if (key_length > payload->size() - 8) {
      *why = "truncated key";
      return std::nullopt;
    }
    if (payload->substr(8, key_length) != meta.model_key()) {
      *why = "made for another mesh file or other options";
      return std::nullopt;
    }
    return decode_model(payload->substr(8 + key_length));
  } catch (const std::exception& e) {
    *why = e.what();
    return std::nullopt;
  }
}

std::string encode_snapshot(std::uint64_t revision, std::string_view state) {
  std::string payload;
  payload.reserve(8 + state.size());
  put_u64(payload, revision);
  payload += state;
  return frame_file(snapshot_kind, snapshot_version, payload);
}

std::optional<std::string_view> decode_snapshot(std::string_view bytes, std::uint64_t revision,
                                                std::string* why) {
  const auto payload = unframe_file(bytes, snapshot_kind, snapshot_version, why);
  if (!payload) return std::nullopt;
  if (payload->size() < 8 || get_u64(*payload) != revision) {
    *why = "it names another revision";
    return std::nullopt;
  }
  return payload->substr(8);
}

std::optional<DeformationModel> DirMeshStore::load_model_cache(std::string* why) const {
  const fs::path path = dir_.mesh_dir(id()) / "model.bin";
  std::error_code ec;
  if (!fs::exists(path, ec)) {
    *why = "no weights cache";
    return std::nullopt;
  }
  try {
    return decode_model_cache(meta_, read_whole_file(path), why);
  } catch (const std::exception& e) {
    *why = e.what();
    return std::nullopt;
  }
}

void DirMeshStore::save_model_cache(const DeformationModel& model) const {
  write_file_durably(dir_.mesh_dir(id()) / "model.bin", encode_model_cache(meta_, model),
                     dir_.faults());
}

Mesh DirMeshStore::load_mesh(const MeshLimits& limits) const {
  if (meta_.source == "demo") return load_demo_mesh(meta_);
  const fs::path path = meta_.source == "upload" ? dir_.mesh_dir(id()) / ("mesh." + meta_.format)
                                                 : fs::path(meta_.mesh_path);
  return read_stored_mesh(meta_, read_whole_file(path, limits.max_bytes), path.string(), limits);
}

void DirMeshStore::open_new_log() {
  log_ = std::make_shared<SegmentLog>(dir_.mesh_dir(id()), 0, 0, dir_.faults());
}

std::uint64_t DirMeshStore::load_newest_snapshot(MeshEditor& editor, RecoveryReport& report,
                                                 bool repair) {
  const MeshFiles files = dir_.list_files(id());
  for (auto it = files.snapshots.rbegin(); it != files.snapshots.rend(); ++it) {
    const std::string name = snapshot_name(*it);
    std::string why;
    try {
      const std::string bytes = read_whole_file(dir_.mesh_dir(id()) / name);
      if (const auto state = decode_snapshot(bytes, *it, &why)) {
        editor.load_state(*state);
        if (editor.revision() == *it) return *it;
        why = "its state is at revision " + std::to_string(editor.revision());
      }
    } catch (const std::exception& e) {
      why = e.what();
    }
    report.notes.push_back(name + " not used: " + why);
    if (repair) {
      dir_.set_aside_file(id(), name);
      report.notes.push_back(name + " moved to aside/");
    }
  }
  if (!repair) throw StorageError("mesh " + id() + ": no snapshot to go back to");
  return 0;
}

std::uint64_t DirMeshStore::replay_from(MeshEditor& editor, std::uint64_t snapshot_revision,
                                        RecoveryReport& report, bool repair) {
  const fs::path dir = dir_.mesh_dir(id());
  const MeshFiles files = dir_.list_files(id());
  if (files.segments.empty() || files.segments.front() != 0) {
    throw StorageError("mesh " + id() + ": the command log's first segment (" + segment_name(0) +
                       ") is missing");
  }
  std::size_t first = 0;
  for (std::size_t i = 0; i < files.segments.size(); ++i) {
    if (files.segments[i] <= snapshot_revision) first = i;
  }
  std::uint64_t last_segment = files.segments[first], last_size = 0;
  for (std::size_t i = first; i < files.segments.size(); ++i) {
    const std::string name = segment_name(files.segments[i]);
    const fs::path path = dir / name;
    // The current segment: only what is durable (the rest is being cut back).
    std::string bytes = read_whole_file(path);
    if (!repair && log_ && files.segments[i] == segments().segment())
      bytes.resize(segments().durable_size());
    const bool last = i + 1 == files.segments.size();
    std::size_t pos = 0;
    std::string damage;
    while (pos < bytes.size()) {
      const std::size_t newline = bytes.find('\n', pos);
      if (newline == std::string::npos) {
        damage = "a record without its newline";
        break;
      }
      const std::string_view line(bytes.data() + pos, newline - pos);
      const auto record = protocol::decode_log_record(line);
      // Records before the snapshot are already in the state.
      if (!record.ok() || record.value().revision > snapshot_revision) {
        damage = replay_record(editor, record, report);
      }
      if (!damage.empty()) break;
      pos = newline + 1;
    }
    last_segment = files.segments[i];
    last_size = pos;
    if (damage.empty()) continue;
    if (!repair) {
      throw StorageError("mesh " + id() + ": " + name + " at byte " + std::to_string(pos) + ": " +
                         damage);
    }
    const bool torn = last && (bytes.find('\n', pos) == std::string::npos ||
                               bytes.find('\n', pos) + 1 == bytes.size());
    if (torn) {
      truncate_file(path, pos, dir_.faults());
      report.notes.push_back("cut a torn last record off " + name + " at byte " +
                             std::to_string(pos) + " (" + damage + ")");
      break;
    }
    // Damage before the end: keep the good records, put the rest aside.
    const fs::path aside = dir_.set_aside_file(id(), name);
    write_file_durably(path, std::string_view(bytes).substr(0, pos), dir_.faults());
    report.notes.push_back("a damaged record in " + name + " at byte " + std::to_string(pos) +
                           " (" + damage + "): served at revision " +
                           std::to_string(editor.revision()) + "; the segment is kept as " +
                           aside.string());
    for (std::size_t j = i + 1; j < files.segments.size(); ++j) {
      dir_.set_aside_file(id(), segment_name(files.segments[j]));
      report.notes.push_back(segment_name(files.segments[j]) + " moved to aside/");
    }
    for (const std::uint64_t s : files.snapshots) {
      if (s > editor.revision()) {
        dir_.set_aside_file(id(), snapshot_name(s));
        report.notes.push_back(snapshot_name(s) + " moved to aside/");
      }
    }
    report.recovered_at = editor.revision();
    break;
  }
  if (repair) {
    log_ = std::make_shared<SegmentLog>(dir, last_segment, last_size, dir_.faults());
  }
  return editor.revision();
}

RecoveryReport DirMeshStore::recover(MeshEditor& editor) {
  RecoveryReport report;
  report.snapshot_revision = load_newest_snapshot(editor, report, true);
  report.revision = replay_from(editor, report.snapshot_revision, report, true);
  reset_counts(report.replayed);
  return report;
}

void DirMeshStore::restore_durable(MeshEditor& editor) {
  RecoveryReport report;
  const std::uint64_t snapshot = load_newest_snapshot(editor, report, false);
  replay_from(editor, snapshot, report, false);
}

void DirMeshStore::start_log_after(std::uint64_t revision) {
  if (segments().segment() != revision) segments().start_segment(revision);
}

void DirMeshStore::write_snapshot(std::uint64_t revision, std::string_view state) const {
  write_file_durably(dir_.mesh_dir(id()) / snapshot_name(revision),
                     encode_snapshot(revision, state), dir_.faults());
  const MeshFiles files = dir_.list_files(id());
  for (std::size_t i = 0; i + kept_snapshots < files.snapshots.size(); ++i) {
    std::error_code ec;
    fs::remove(dir_.mesh_dir(id()) / snapshot_name(files.snapshots[i]), ec);
  }
}

std::string DirMeshStore::history() const {
  const MeshFiles files = dir_.list_files(id());
  std::string out;
  for (const std::uint64_t segment : files.segments) {
    std::string bytes = read_whole_file(dir_.mesh_dir(id()) / segment_name(segment));
    if (log_ && segment == segments().segment())
      bytes.resize(std::min<std::size_t>(bytes.size(), segments().durable_size()));
    out += bytes;
  }
  return out;
}

void DirMeshStore::remove() const {
  dir_.remove_mesh(id());
}

std::optional<StoredMesh> DataDirStorage::find(const std::string& id) {
  std::error_code ec;
  if (!std::filesystem::exists(dir_.mesh_dir(id) / "meta.json", ec)) return std::nullopt;
  return dir_.read_meta(id);
}

bool DataDirStorage::create_mesh(const StoredMesh& meta, std::string_view file,
                                 StoredMesh* existing) {
  if (std::optional<StoredMesh> stored = find(meta.id)) {
    if (existing) *existing = std::move(*stored);
    return false;
  }
  dir_.create_mesh(meta, file);
  return true;
}

void DataDirStorage::remove_mesh(const std::string& id) {
  dir_.remove_mesh(id);
}

std::shared_ptr<MeshStore> DataDirStorage::open(StoredMesh meta, SnapshotPolicy policy,
                                                std::uint64_t /*epoch*/) {
  return std::make_shared<DirMeshStore>(dir_, std::move(meta), policy);
}

}  // namespace deformd::server
