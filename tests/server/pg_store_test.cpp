// The shared store (server/pg_store.hpp) against a real PostgreSQL started here on a free
// loopback port: leases, the fence of a lost lease and of the (mesh, revision) key, recovery of
// another instance's log, a lease freed by its holder's session ending, and the MeshStorage
// contract that it and the data directory keep. PostgreSQL comes from scripts/setup.sh
// --services.

#include "server/pg_store.hpp"

#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <glob.h>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <thread>

#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>

#include "core/editor.hpp"
#include "core/generate.hpp"
#include "core/model.hpp"
#include "protocol/crc32c.hpp"
#include "protocol/log_record.hpp"

namespace deformd::server {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;

int run(const std::string& command) {
  const int status = std::system(command.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

std::uint16_t free_port() {
  boost::asio::io_context io;
  boost::asio::ip::tcp::acceptor acceptor(
      io, {boost::asio::ip::make_address("127.0.0.1"), 0});
  return acceptor.local_endpoint().port();
}

/// Debian's newest PostgreSQL binaries (/usr/lib/postgresql/N/bin), or "".
std::string postgres_bin() {
  glob_t found{};
  std::string newest;
  if (::glob("/usr/lib/postgresql/*/bin/initdb", 0, nullptr, &found) == 0) {
    int best = -1;
    for (std::size_t i = 0; i < found.gl_pathc; ++i) {
      const std::string path = found.gl_pathv[i];
      const int version = std::atoi(path.c_str() + std::string("/usr/lib/postgresql/").size());
      if (version > best) {
        best = version;
        newest = fs::path(path).parent_path().string();
      }
    }
  }
  ::globfree(&found);
  return newest;
}

/// A PostgreSQL cluster in a temporary directory on 127.0.0.1 (as the postgres user when this
/// runs as root: initdb refuses root), database "deformd"; stopped and removed when this goes.
class Postgres {
 public:
  Postgres() {
    bin_ = postgres_bin();
    if (bin_.empty()) throw std::runtime_error("no PostgreSQL: scripts/setup.sh --services");
    char pattern[] = "/tmp/deformd-pg-XXXXXX";
    if (!::mkdtemp(pattern)) throw std::runtime_error("mkdtemp failed");
    root_ = pattern;
    fs::permissions(root_, fs::perms::others_exec, fs::perm_options::add);
    data_ = root_ + "/data";
    fs::create_directory(data_);
    as_postgres_ = ::geteuid() == 0 ? "runuser -u postgres -- " : "";
    if (::geteuid() == 0) run("chown postgres " + data_);
    port_ = free_port();
    const std::string log = root_ + "/log";
    if (run("cd / && " + as_postgres_ + bin_ + "/initdb -D " + data_ +
            " -U deformd --auth=trust -E UTF8 --no-locale >" + log + " 2>&1") != 0 ||
        run("cd / && " + as_postgres_ + bin_ + "/pg_ctl start -s -w -D " + data_ + " -l " + data_ +
            "/server.log -o \"-p " + std::to_string(port_) +
            " -c listen_addresses=127.0.0.1 -c unix_socket_directories=''\" >>" + log +
            " 2>&1") != 0 ||
        run(bin_ + "/createdb -h 127.0.0.1 -p " + std::to_string(port_) +
            " -U deformd deformd >>" + log + " 2>&1") != 0) {
      throw std::runtime_error("PostgreSQL did not start: see " + log);
    }
  }
  ~Postgres() {
    run("cd / && " + as_postgres_ + bin_ + "/pg_ctl stop -s -m immediate -D " + data_ +
        " >/dev/null 2>&1");
    std::error_code ignored;
    fs::remove_all(root_, ignored);
  }
  std::string url() const {
    return "postgresql://deformd@127.0.0.1:" + std::to_string(port_) + "/deformd";
  }

 private:
  std::string bin_, root_, data_, as_postgres_;
  std::uint16_t port_ = 0;
};

SharedStoreOptions options_for(const Postgres& pg, const std::string& instance, double lease) {
  SharedStoreOptions o;
  o.url = pg.url();
  o.instance = instance;
  o.lease_seconds = lease;
  return o;
}

/// A small pillar's mesh file as an upload would store it.
struct StoredPillar {
  std::string bytes;
  StoredMesh meta;
};

StoredPillar stored_pillar(const std::string& id) {
  PillarOptions pillar;
  pillar.across = 2;
  pillar.along = 6;
  StoredPillar p;
  p.bytes = write_mesh(make_square_pillar(pillar), MeshFormat::off);
  p.meta.id = id;
  p.meta.source = "upload";
  p.meta.format = "off";
  p.meta.mesh_bytes = p.bytes.size();
  p.meta.mesh_crc32c = protocol::crc32c(p.bytes);
  return p;
}

Command move_to(std::uint32_t point, double z) {
  MoveCommand move;
  move.points.push_back({point, false, {0.1, 0.2, z}});
  return Command{move, std::nullopt};
}

class SharedStore : public ::testing::Test {
 protected:
  Postgres pg_;
};

/// What the server needs of a MeshStorage, checked the same way on `storage`: a mesh created
/// is found with its meta, a second create of its id is refused and names the stored one, the
/// store opened for it reads its file back, and after its removal it is gone and can be made
/// again. `epoch`: a lease the storage's writes may carry (0 where there is none).
void expect_mesh_storage_contract(MeshStorage& storage,
                                  const std::function<std::uint64_t()>& epoch) {
  const StoredPillar p = stored_pillar("contract");
  EXPECT_FALSE(storage.find("contract"));
  StoredMesh existing;
  ASSERT_TRUE(storage.create_mesh(p.meta, p.bytes, &existing));
  const std::optional<StoredMesh> found = storage.find("contract");
  ASSERT_TRUE(found);
  EXPECT_EQ(found->format, "off");
  EXPECT_EQ(found->mesh_crc32c, p.meta.mesh_crc32c);
  EXPECT_EQ(found->mesh_bytes, p.bytes.size());

  StoredPillar other = stored_pillar("contract");
  other.meta.mesh_crc32c ^= 1;
  EXPECT_FALSE(storage.create_mesh(other.meta, other.bytes, &existing));
  EXPECT_EQ(existing.mesh_crc32c, p.meta.mesh_crc32c) << "the stored one, unchanged";
  EXPECT_FALSE(storage.create_mesh(other.meta, other.bytes, nullptr));

  const std::shared_ptr<MeshStore> store = storage.open(*found, SnapshotPolicy{}, epoch());
  ASSERT_TRUE(store);
  EXPECT_EQ(store->id(), "contract");
  const Mesh mesh = store->load_mesh(MeshLimits{});
  EXPECT_EQ(write_mesh(mesh, MeshFormat::off), p.bytes);

  storage.remove_mesh("contract");
  EXPECT_FALSE(storage.find("contract"));
  EXPECT_TRUE(storage.create_mesh(p.meta, p.bytes, nullptr)) << "made again after its removal";
}

// The two implementations of MeshStorage keep one contract: the data directory of a single
// instance and the shared store of a cluster.
TEST_F(SharedStore, TheDataDirectoryAndTheSharedStoreKeepOneStorageContract) {
  char pattern[] = "/tmp/deformd-storage-XXXXXX";
  ASSERT_TRUE(::mkdtemp(pattern));
  const fs::path root = pattern;
  {
    const DataDir dir(root / "data", StorageFaults{});
    DataDirStorage local(dir);
    EXPECT_FALSE(local.shared());
    expect_mesh_storage_contract(local, [] { return std::uint64_t{0}; });
  }
  PgStore shared(options_for(pg_, "a", 5));
  EXPECT_TRUE(shared.shared());
  expect_mesh_storage_contract(shared, [&] { return shared.acquire("contract").epoch; });
  std::error_code ignored;
  fs::remove_all(root, ignored);
}

TEST_F(SharedStore, ALostLeaseFencesItsHolderAndTheKeyRefusesASecondWrite) {
  PgStore a(options_for(pg_, "a", 0.5)), b(options_for(pg_, "b", 0.5));
  const StoredPillar pillar = stored_pillar("m");
  ASSERT_TRUE(a.create_mesh(pillar.meta, pillar.bytes, nullptr));
  StoredMesh existing;
  EXPECT_FALSE(b.create_mesh(pillar.meta, pillar.bytes, &existing));
  EXPECT_EQ(existing.mesh_crc32c, pillar.meta.mesh_crc32c);

  const Claim first = a.acquire("m");
  ASSERT_TRUE(first.taken);
  auto store_a = a.open(pillar.meta, {}, first.epoch);
  store_a->open_new_log();
  store_a->append(1, move_to(1, 0.5), std::nullopt, false, 0);
  EXPECT_TRUE(store_a->log()->sync());

  // Held and live: b is told who holds it (and asks for it).
  const Claim refused = b.acquire("m");
  EXPECT_FALSE(refused.taken);
  EXPECT_EQ(refused.holder, "a");

  // a does not renew (no renewals started): past the lease, b takes it.
  std::this_thread::sleep_for(700ms);
  const Claim second = b.acquire("m");
  ASSERT_TRUE(second.taken);
  EXPECT_GT(second.epoch, first.epoch);

  // a's next write is refused by the lease check and a learns it lost the mesh.
  store_a->append(2, move_to(2, 0.6), std::nullopt, false, 0);
  EXPECT_FALSE(store_a->log()->sync());
  EXPECT_FALSE(store_a->owned());
  EXPECT_THROW(store_a->log()->rollback(), StorageError);

  // b recovers a's record and goes on.
  auto model = precompute_model(
      read_mesh(pillar.bytes, MeshFormat::off, "pillar", MeshLimits{}));
  MeshEditor editor_b(model);
  auto store_b = b.open(pillar.meta, {}, second.epoch);
  const RecoveryReport report = store_b->recover(editor_b);
  EXPECT_EQ(report.revision, 1u);
  EXPECT_EQ(report.replayed, 1u);
  editor_b.apply(move_to(2, 0.7));
  store_b->append(2, move_to(2, 0.7), std::nullopt, false, 0);
  EXPECT_TRUE(store_b->log()->sync());
  EXPECT_TRUE(store_b->owned());

  // Even the lease's holder cannot write a revision twice: a log that starts from 0 again fails
  // on the (mesh, revision) key and is fenced like a lost lease.
  auto forked = b.open(pillar.meta, {}, second.epoch);
  forked->open_new_log();
  forked->append(1, move_to(3, 0.1), std::nullopt, false, 0);
  EXPECT_FALSE(forked->log()->sync());
  EXPECT_FALSE(forked->owned());

  // The log is a's revision 1 then b's revision 2, nothing else.
  const std::string history = store_b->history();
  EXPECT_EQ(history, protocol::encode_log_record(1, move_to(1, 0.5)) +
                         protocol::encode_log_record(2, move_to(2, 0.7)));
}

TEST_F(SharedStore, ASnapshotInManyPartsRestoresTheEditorBitForBit) {
  SharedStoreOptions options = options_for(pg_, "a", 30);
  options.snapshot_part_bytes = 1000;  // many parts, the last one short
  PgStore a(options);
  const StoredPillar pillar = stored_pillar("s");
  ASSERT_TRUE(a.create_mesh(pillar.meta, pillar.bytes, nullptr));
  const Claim claim = a.acquire("s");
  ASSERT_TRUE(claim.taken);
  const DeformationModel model =
      precompute_model(read_mesh(pillar.bytes, MeshFormat::off, "pillar", MeshLimits{}));
  MeshEditor editor(model);
  auto store = a.open(pillar.meta, {}, claim.epoch);
  store->open_new_log();
  for (std::uint64_t r = 1; r <= 3; ++r) {
    const Command command = move_to(static_cast<std::uint32_t>(r), 0.2 * double(r));
    editor.apply(command);
    store->append(r, command, std::nullopt, false, 0);
  }
  store->begin_snapshot(3);  // stores the records first
  const std::string state = editor.save_state();
  ASSERT_GT(state.size(), 3 * options.snapshot_part_bytes);
  store->write_snapshot(3, state);
  // A later one of an unstored revision is refused; a leftover part of it is ignored.
  EXPECT_THROW(store->write_snapshot(9, state), StorageError);

  MeshEditor restored(model);
  auto again = a.open(pillar.meta, {}, claim.epoch);
  const RecoveryReport report = again->recover(restored);
  EXPECT_EQ(report.snapshot_revision, 3u);
  EXPECT_EQ(report.replayed, 0u);
  EXPECT_TRUE(report.notes.empty()) << report.notes.front();
  EXPECT_EQ(restored.revision(), 3u);
  EXPECT_EQ(restored.positions(), editor.positions());
  EXPECT_EQ(restored.save_state(), state);
}

TEST_F(SharedStore, ALeaseIsFreeOnceItsHoldersProcessIsKilled) {
  const StoredPillar pillar = stored_pillar("k");
  {
    PgStore setup(options_for(pg_, "setup", 60));
    ASSERT_TRUE(setup.create_mesh(pillar.meta, pillar.bytes, nullptr));
  }
  // The holder, in a child process: takes a minute's lease, says so, waits to be killed.
  int ready[2];
  ASSERT_EQ(::pipe(ready), 0);
  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    try {
      PgStore a(options_for(pg_, "a", 60));
      const char ok = a.acquire("k").taken ? 'y' : 'n';
      (void)!::write(ready[1], &ok, 1);
      ::pause();
    } catch (...) {
    }
    ::_exit(1);
  }
  char ok = 0;
  ASSERT_EQ(::read(ready[0], &ok, 1), 1);
  ASSERT_EQ(ok, 'y');
  PgStore b(options_for(pg_, "b", 60));
  EXPECT_FALSE(b.acquire("k").taken);  // a minute's lease, a live holder
  ::kill(child, SIGKILL);
  ::waitpid(child, nullptr, 0);
  // Its database session ends with it: the lease is free long before it expires.
  const auto deadline = std::chrono::steady_clock::now() + 5s;
  bool taken = false;
  while (!taken && std::chrono::steady_clock::now() < deadline) {
    taken = b.acquire("k").taken;
    if (!taken) std::this_thread::sleep_for(20ms);
  }
  EXPECT_TRUE(taken);
  ::close(ready[0]);
  ::close(ready[1]);
}

TEST_F(SharedStore, AWantedLeaseIsReportedToItsHolderWhichReleasesIt) {
  const StoredPillar pillar = stored_pillar("w");
  PgStore a(options_for(pg_, "a", 60)), b(options_for(pg_, "b", 60));
  ASSERT_TRUE(a.create_mesh(pillar.meta, pillar.bytes, nullptr));
  const Claim held = a.acquire("w");
  ASSERT_TRUE(held.taken);
  std::mutex mutex;
  std::vector<std::pair<std::string, bool>> reports;
  a.start_renewals([&](const std::string& id, std::uint64_t epoch, bool wanted) {
    std::lock_guard lock(mutex);
    reports.emplace_back(id, wanted);
    if (wanted) a.release(id, epoch);
  });
  EXPECT_FALSE(b.acquire("w").taken);  // asks for it
  const auto deadline = std::chrono::steady_clock::now() + 5s;
  bool taken = false;
  while (!taken && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(100ms);
    taken = b.acquire("w").taken;
  }
  EXPECT_TRUE(taken);
  std::lock_guard lock(mutex);
  ASSERT_FALSE(reports.empty());
  EXPECT_EQ(reports.front(), std::make_pair(std::string("w"), true));
  // The listing names the new owner.
  const auto listing = b.list();
  ASSERT_EQ(listing.size(), 1u);
  EXPECT_EQ(listing[0].owner, "b");
}

}  // namespace
}  // namespace deformd::server
