#pragma once
// The data directory (--data-dir): every mesh's source, options, weights cache, command log and
// snapshots, written so that what the server acknowledges survives a crash (PROTOCOL.md 6).
//
//   DIR/meshes/ID/meta.json            what the mesh is: source, options, mesh file and its CRC
//   DIR/meshes/ID/mesh.EXT             an upload's file as received (absent for --mesh and demo)
//   DIR/meshes/ID/model.bin            cache: control points and weights (framed, checksummed)
//   DIR/meshes/ID/log-R.jsonl          the command log from revision R + 1 on (log_record.hpp)
//   DIR/meshes/ID/snapshot-R.bin       the editor's state at revision R (framed, checksummed)
//   DIR/meshes/ID/aside/               damaged files kept for inspection, never read again
//
// R is 20 decimal digits. Every file but a log is written whole: to a temporary name, fsync'd,
// renamed, the directory fsync'd. A log grows by appends; fdatasync makes them durable.

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <filesystem>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

namespace deformd::server {

/// A storage operation that failed; the message names the file and the OS error.
class StorageError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// Test hook (DEFORMD_TEST_STORAGE_FAULT=PATH): while PATH exists, every write, fsync and
/// rename of the data directory fails as a full disk would (ENOSPC). Empty path: no faults.
struct StorageFaults {
  std::string path;
  /// Throws StorageError("... (test fault)") when the fault file exists.
  void check(const std::filesystem::path& file) const;
};

/// A whole file in the frame every binary file uses: "DEFORMD\0", a 4-byte kind ("MODL",
/// "SNAP"), the kind's format version (u32), the payload length (u64), the payload's CRC-32C
/// (u32), then the payload. Little-endian.
std::string frame_file(std::string_view kind, std::uint32_t version, std::string_view payload);
/// The payload of a framed file, or nullopt with *why set ("truncated", "checksum mismatch",
/// "format version 3, expected 1", ...).
std::optional<std::string_view> unframe_file(std::string_view bytes, std::string_view kind,
                                             std::uint32_t version, std::string* why);

/// Reads a whole file (at most max_bytes; more is an error). Throws StorageError.
std::string read_whole_file(const std::filesystem::path& path,
                            std::size_t max_bytes = std::size_t{1} << 34);
/// Writes `bytes` to `path` atomically and durably (temporary, fsync, rename, fsync of the
/// directory). Throws StorageError; then `path` is as it was.
void write_file_durably(const std::filesystem::path& path, std::string_view bytes,
                        const StorageFaults& faults);
/// fsync of a directory (so that a rename or a new file in it survives a crash).
void fsync_directory(const std::filesystem::path& dir);

/// What meta.json says about a stored mesh.
struct StoredMesh {
  std::string id;
  std::string source;             ///< "upload", "file" or "demo"
  std::string format;             ///< obj, off, ply, stl: an upload's file, or the --mesh file's
  std::string mesh_path;          ///< "file": the --mesh path (absolute); else empty
  std::uint32_t mesh_crc32c = 0;  ///< of the mesh file's bytes (demo: of its arrays)
  std::uint64_t mesh_bytes = 0;
  std::uint64_t fingerprint = 0;  ///< an upload's body and options (PUT answers 200 on a match)
  std::uint64_t vertices = 0, faces = 0;  ///< as read (for the memory budget before loading)
  std::vector<std::pair<std::string, std::string>> options;  ///< model_option_values
  /// The key a weights cache must carry to be used: the mesh's CRC and size and the options.
  std::string model_key() const;
};

/// meta.json's text for `meta`.
std::string stored_mesh_json(const StoredMesh& meta);
/// The StoredMesh of meta.json's `text`, which must name `id`. Throws std::exception (nlohmann's
/// or std::runtime_error) when it does not parse.
StoredMesh parse_stored_mesh(std::string_view text, const std::string& id);

/// The segments and snapshots of one mesh directory, by revision, ascending.
struct MeshFiles {
  std::vector<std::uint64_t> segments;   ///< log-R.jsonl: records from revision R + 1
  std::vector<std::uint64_t> snapshots;  ///< snapshot-R.bin
};

std::string segment_name(std::uint64_t revision);
std::string snapshot_name(std::uint64_t revision);

/// The data directory's layout and whole-file operations. Thread-safe (no state but paths).
class DataDir {
 public:
  /// Creates DIR and DIR/meshes when missing and checks that DIR is writable. Throws
  /// StorageError naming the directory.
  DataDir(std::filesystem::path root, StorageFaults faults);

  const std::filesystem::path& root() const { return root_; }
  const StorageFaults& faults() const { return faults_; }
  std::filesystem::path mesh_dir(const std::string& id) const;
  /// Ids of the stored meshes (directories with a meta.json), sorted.
  std::vector<std::string> stored_ids() const;
  /// Reads meta.json. Throws StorageError when it is missing or does not parse.
  StoredMesh read_meta(const std::string& id) const;
  /// Stores a new mesh durably: a temporary directory with meta.json, the upload's bytes as
  /// mesh.FORMAT (when not empty) and an empty first log segment, fsync'd, renamed to its
  /// place, the parent fsync'd. Throws StorageError (nothing left behind).
  void create_mesh(const StoredMesh& meta, std::string_view upload_bytes) const;
  /// Removes a mesh's directory: renamed away first (atomic), then deleted. Throws StorageError.
  void remove_mesh(const std::string& id) const;
  /// Moves a whole mesh directory aside as DIR/meshes/.aside-ID-TIME (no longer loaded).
  std::filesystem::path set_aside_mesh(const std::string& id, const std::string& why) const;
  /// Moves one file of a mesh into its aside/ directory; returns the new path.
  std::filesystem::path set_aside_file(const std::string& id, const std::string& name) const;
  MeshFiles list_files(const std::string& id) const;

 private:
  /// Removes what a crash left half made (called on opening): .new-* and .deleted-* mesh
  /// directories and *.tmp-* files.
  void remove_leftovers() const;

  std::filesystem::path root_;
  StorageFaults faults_;
};

/// An open file; closed when the last holder lets go (a sync in flight keeps it open).
class FileHandle {
 public:
  FileHandle(int fd, std::filesystem::path path) : fd_(fd), path_(std::move(path)) {}
  ~FileHandle();
  FileHandle(const FileHandle&) = delete;
  FileHandle& operator=(const FileHandle&) = delete;
  int fd() const { return fd_; }
  const std::filesystem::path& path() const { return path_; }

 private:
  int fd_;
  std::filesystem::path path_;
};

/// One mesh's command log, as the journal sees it: records are appended (in revision order) and
/// later made durable by sync(). After any failure the log is failed: every later sync fails
/// too, until rollback() drops what was not durable. Thread-safe: append and rollback on the
/// mesh's strand, sync on the journal's thread. Implementations: SegmentLog (a data directory's
/// files) and the shared store's (pg_store.hpp).
class CommandLog {
 public:
  virtual ~CommandLog() = default;
  /// Appends the record of `revision` (whole, or fails) and returns the log's generation, which
  /// a later rollback() changes: a record of an older generation was dropped. Throws
  /// StorageError (then the log is failed).
  virtual std::uint64_t append(std::uint64_t revision, std::string_view record) = 0;
  virtual std::uint64_t generation() const = 0;
  /// Makes everything appended so far durable. Returns false when this or an earlier
  /// operation failed (logged once by the caller).
  virtual bool sync() = 0;
  /// After a failure: drops what was not durable and clears the failure. Throws StorageError
  /// when that fails too (the log stays failed).
  virtual void rollback() = 0;
  virtual bool failed() const = 0;
};

/// A data directory's command log: appends go to the current segment file at once (write(2));
/// sync() is an fdatasync; rollback() cuts the segment back to its durable size.
class SegmentLog final : public CommandLog {
 public:
  /// Opens DIR/log-`segment`.jsonl for appending; its first `size` bytes are durable.
  SegmentLog(std::filesystem::path dir, std::uint64_t segment, std::uint64_t size,
             const StorageFaults& faults);

  std::uint64_t append(std::uint64_t revision, std::string_view record) override;
  std::uint64_t generation() const override;
  bool sync() override;
  /// Syncs the current segment and starts log-`revision`.jsonl (the records after `revision`).
  /// Throws StorageError (then the old segment stays current).
  void start_segment(std::uint64_t revision);
  void rollback() override;
  bool failed() const override { return failed_.load(); }
  std::uint64_t segment() const;
  /// Bytes of the current segment known durable.
  std::uint64_t durable_size() const;
  /// Bytes appended since the segment started.
  std::uint64_t written_size() const;

 private:
  const std::filesystem::path dir_;
  const StorageFaults& faults_;
  mutable std::mutex mutex_;
  std::shared_ptr<FileHandle> file_;
  std::uint64_t segment_ = 0;
  std::uint64_t written_ = 0, durable_ = 0;
  std::uint64_t generation_ = 0;
  std::atomic<bool> failed_{false};
};

/// Group commit: one thread that makes queued log appends durable and then runs what waited for
/// them, in the order queued. Records that arrive while an fdatasync runs go together in the
/// next one; there is no added wait (the window is the previous fdatasync's duration).
class Journal {
 public:
  Journal();
  ~Journal();  ///< runs what is queued, then stops
  Journal(const Journal&) = delete;
  Journal& operator=(const Journal&) = delete;

  /// After everything appended to `log` so far is durable (or failed), calls done(stored);
  /// stored is false when the sync failed or the log was rolled back past `generation`.
  void commit(std::shared_ptr<CommandLog> log, std::uint64_t generation,
              std::function<void(bool stored)> done);
  /// Runs what is queued and stops the thread (idempotent; later items run on the caller).
  void stop();
  /// Runs `done` after everything queued before it.
  void then(std::function<void()> done);
  /// Items waiting (for metrics and tests).
  std::size_t pending() const;
  std::uint64_t syncs() const { return syncs_.load(); }

 private:
  struct Item {
    std::shared_ptr<CommandLog> log;  ///< null: a plain `then`
    std::uint64_t generation = 0;
    std::function<void(bool)> done;
  };
  void run_batch(std::deque<Item>& batch);
  void run();

  mutable std::mutex mutex_;
  std::condition_variable wake_;
  std::deque<Item> queue_;
  bool stopping_ = false;
  std::atomic<std::uint64_t> syncs_{0};
  std::thread thread_;
};

}  // namespace deformd::server
