// Several instances behind nginx with PostgreSQL as the shared store (docs/SCALING.md), started
// by scripts/cluster.sh on loopback ports: routing by mesh id, the mesh list, failover after a
// SIGKILL, a paused (stale) owner fenced off, and the load tool through the proxy. nginx and
// PostgreSQL come from scripts/setup.sh --services.

#include <signal.h>
#include <sys/wait.h>

#include <cstdio>
#include <fstream>
#include <iterator>
#include <set>
#include <sstream>
#include <stdexcept>
#include <thread>

#include "server_harness.hpp"

namespace deformd::test {
namespace {

namespace fs = std::filesystem;

/// Lease of the cluster's instances: short, so that a paused owner's lease runs out quickly.
constexpr double lease_seconds = 2;

std::string read_text(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

/// Runs `command` (through sh); returns its exit status and its standard output.
std::pair<int, std::string> run(const std::string& command) {
  std::string out;
  FILE* pipe = popen(command.c_str(), "r");
  if (!pipe) throw std::runtime_error("popen failed: " + command);
  char buffer[4096];
  while (std::size_t n = std::fread(buffer, 1, sizeof buffer, pipe)) out.append(buffer, n);
  const int status = pclose(pipe);
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, out};
}

struct Instance {
  std::string name;
  std::uint16_t port = 0;
  pid_t pid = 0;
};

/// scripts/cluster.sh start ... in a temporary directory; stopped when this goes.
class Cluster {
 public:
  Cluster(int instances, const std::vector<std::string>& flags) {
    dir_ = dir_holder_.file("cluster");
    fs::create_directories(dir_);
    std::string command = std::string(DEFORMD_SOURCE_DIR) + "/scripts/cluster.sh start --dir " +
                          dir_ + " --instances " + std::to_string(instances) +
                          " --port 0 --binary " + DEFORMD_BINARY + " --";
    for (const auto& f : flags) command += " " + f;
    // The parent (a mkdtemp directory) must let the postgres user reach D.
    fs::permissions(dir_holder_.file(""), fs::perms::others_exec, fs::perm_options::add);
    const auto [status, out] = run(command + " 2>" + dir_ + "/start.log");
    if (status != 0) {
      throw std::runtime_error("cluster.sh start failed (" + std::to_string(status) +
                               "): " + read_text(dir_ + "/start.log"));
    }
    last_line_ = out;
    const json info = json::parse(read_text(dir_ + "/cluster.json"));
    proxy_ = info.at("proxy_port").get<std::uint16_t>();
    postgres_port_ = info.at("postgres_port").get<std::uint16_t>();
    for (const auto& i : info.at("instances")) {
      instances_.push_back({i.at("name").get<std::string>(), i.at("port").get<std::uint16_t>(),
                            i.at("pid").get<pid_t>()});
    }
  }
  ~Cluster() {
    for (const auto& i : instances_) kill(i.pid, SIGCONT);
    run(std::string(DEFORMD_SOURCE_DIR) + "/scripts/cluster.sh stop --dir " + dir_ +
        " >/dev/null 2>&1");
  }

  std::uint16_t proxy() const { return proxy_; }
  const std::vector<Instance>& instances() const { return instances_; }
  const Instance& instance(const std::string& name) const {
    for (const auto& i : instances_) {
      if (i.name == name) return i;
    }
    throw std::runtime_error("no instance " + name);
  }
  const std::string& start_output() const { return last_line_; }
  std::string log_of(const Instance& i) const {
    for (std::size_t k = 0; k < instances_.size(); ++k) {
      if (instances_[k].name == i.name) {
        return read_text(dir_ + "/instance-" + std::to_string(k + 1) + ".log");
      }
    }
    return "";
  }
  /// One SQL query's rows, '|'-separated, through psql (PostgreSQL's client).
  std::string sql(const std::string& query) const {
    const auto [status, out] = run("psql -X -q -A -t -h 127.0.0.1 -p " +
                                   std::to_string(postgres_port_) + " -U deformd deformd -c \"" +
                                   query + "\" 2>&1");
    if (status != 0) throw std::runtime_error("psql failed: " + out);
    return out;
  }

 private:
  TempDir dir_holder_;
  std::string dir_;
  std::uint16_t proxy_ = 0, postgres_port_ = 0;
  std::vector<Instance> instances_;
  std::string last_line_;
};

std::vector<std::string> cluster_flags() {
  return {"--inner", "16", "--outer", "32", "--lease-seconds", std::to_string(lease_seconds),
          "--max-connections-per-address", "0", "--snapshot-commands", "7"};
}

/// Waits until the mesh `id` is ready through `port` (a GET claims it where the proxy sends it;
/// mesh_moved while another instance hands it over); returns the instance that answered.
std::string wait_ready(std::uint16_t port, const std::string& id, std::chrono::seconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < deadline) {
    try {
      const HttpResult r = http_get(port, "/api/meshes/" + id);
      if (r.status == 200 && r.parsed().value("state", "") == "ready") {
        return r.header("x-deformd-instance");
      }
    } catch (const std::exception&) {
      // A connection through the proxy to an instance that just died.
    }
    std::this_thread::sleep_for(50ms);
  }
  return "";
}

/// Uploads the small pillar as `id` through `port` (PUT: the proxy routes it by its id) and
/// waits until it is ready there. Returns the instance that answered.
std::string upload_and_wait(std::uint16_t port, const std::string& id, const std::string& body) {
  const HttpResult put =
      http_request(port, http::verb::put, "/api/meshes/" + id + "?format=off", body);
  EXPECT_TRUE(put.status == 201 || put.status == 200) << put.status << " " << put.body;
  const std::string instance = wait_ready(port, id, 60s);
  EXPECT_FALSE(instance.empty()) << "mesh " << id << " not ready within 60 s";
  return instance;
}

/// A move command of point `point` to `to`.
json move(std::uint32_t point, float z) {
  return {{"op", "move"}, {"points", json::array({{{"id", point}, {"to", {0.1, 0.2, z}}}})}};
}

/// POST of one command through `port`, retried while the mesh is moving or loading (mesh_moved,
/// not_ready) for at most `timeout`. Returns the last answer.
HttpResult post_until_applied(std::uint16_t port, const std::string& id, const json& cmd,
                              std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  HttpResult r;
  while (true) {
    try {
      r = http_request(port, http::verb::post, "/api/meshes/" + id + "/commands", cmd.dump());
      if (r.status == 200) return r;
      const std::string code = r.parsed()["error"].value("code", "");
      if (code != "mesh_moved" && code != "not_ready") return r;
    } catch (const std::exception&) {
      // The proxy may answer 502 while it finds the dead instance out; a connection may fail.
    }
    if (std::chrono::steady_clock::now() > deadline) return r;
    std::this_thread::sleep_for(50ms);
  }
}

/// Positions of `mesh_file` (uploaded with the default options) as `deformd apply` makes them
/// from the stored log.
std::vector<float> applied_positions(const TempDir& dir, const std::string& mesh_file,
                                     const std::string& history) {
  const std::string log = dir.file("history.jsonl"), out = dir.file("applied.off");
  std::ofstream(log) << history;
  const auto [status, text] = run(std::string(DEFORMD_BINARY) + " apply " + mesh_file +
                                  " --commands " + log + " --out " + out + " 2>&1");
  EXPECT_EQ(status, 0) << text;
  return read_positions(out);
}

TEST(Cluster, TwelveMeshesEachLandOnOneInstanceAndTheListIsTheSameEverywhere) {
  Cluster cluster(3, cluster_flags());
  EXPECT_NE(cluster.start_output().find("editor: http://127.0.0.1:" +
                                        std::to_string(cluster.proxy()) + "/"),
            std::string::npos)
      << cluster.start_output();
  TempDir dir;
  const std::string body = read_text(write_small_pillar(dir));
  std::map<std::string, std::string> owner;  // mesh -> instance
  for (int k = 0; k < 12; ++k) {
    std::string id = "m";  // (not "m" + ...: a false -Wrestrict of GCC 12)
    id += std::to_string(k);
    owner[id] = upload_and_wait(cluster.proxy(), id, body);
    ASSERT_FALSE(owner[id].empty());
  }
  // Clients on every mesh through the proxy: HTTP commands and a WebSocket client each.
  for (const auto& [id, instance] : owner) {
    WsClient ws(cluster.proxy(), "/ws?mesh=" + id);
    MeshView view;
    open_mesh(ws, view, id);
    for (int i = 0; i < 3; ++i) {
      const json reply = command(ws, view, move(static_cast<std::uint32_t>(i + 1), 0.1f * i));
      EXPECT_EQ(reply.value("ok", false), true) << reply.dump();
    }
    for (int i = 0; i < 2; ++i) {
      const HttpResult r = http_request(cluster.proxy(), http::verb::post,
                                        "/api/meshes/" + id + "/commands", move(5, 0.5f).dump());
      EXPECT_EQ(r.status, 200u) << r.body;
      EXPECT_EQ(r.header("x-deformd-instance"), instance) << id;
    }
    EXPECT_EQ(http_get(cluster.proxy(), "/api/meshes/" + id).header("x-deformd-instance"),
              instance);
  }
  // Each instance's metrics: a mesh's commands were applied on its owner only.
  std::map<std::string, std::string> held_by;
  for (const Instance& i : cluster.instances()) {
    const std::string metrics = http_get(i.port, "/metrics").body;
    EXPECT_NE(metrics.find("deformd_instance_info{instance=\"" + i.name + "\"} 1"),
              std::string::npos);
    for (const auto& [id, instance] : owner) {
      const double commands =
          metric_value(metrics, "deformd_mesh_commands_total{mesh=\"" + id + "\"}");
      if (commands < 0) continue;
      EXPECT_TRUE(held_by.emplace(id, i.name).second) << id << " held by two instances";
      EXPECT_EQ(commands, 5) << id << " on " << i.name;
    }
  }
  for (const auto& [id, instance] : owner) EXPECT_EQ(held_by[id], instance) << id;
  // A PUT's instance precomputed from the upload it read, not from a second read of the store.
  for (const auto& [id, instance] : owner) {
    const std::string log = cluster.log_of(cluster.instance(instance));
    const std::size_t at = log.find("mesh " + id + " ready (");
    ASSERT_NE(at, std::string::npos) << instance << ": " << log;
    const std::string line = log.substr(at, log.find('\n', at) - at);
    EXPECT_NE(line.find("precomputed from the upload"), std::string::npos) << line;
  }
  // The list is the store's: the same through every instance and through the proxy.
  const std::string through_proxy = http_get(cluster.proxy(), "/api/meshes").body;
  const json list = json::parse(through_proxy)["meshes"];
  std::set<std::string> listed;
  for (const auto& m : list) {
    listed.insert(m["id"].get<std::string>());
    if (owner.count(m["id"].get<std::string>())) {
      EXPECT_EQ(m["revision"], 5) << m.dump();
      EXPECT_EQ(m["state"], "ready") << m.dump();
      EXPECT_EQ(m["instance"], owner[m["id"].get<std::string>()]) << m.dump();
    }
  }
  for (const auto& [id, instance] : owner) EXPECT_TRUE(listed.count(id)) << id;
  for (const Instance& i : cluster.instances()) {
    EXPECT_EQ(http_get(i.port, "/api/meshes").body, through_proxy) << i.name;
  }
}

TEST(Cluster, ADeleteAtAnotherInstanceHandsTheMeshOverAndAPostIsLoadedWhereTheProxySendsIt) {
  Cluster cluster(3, cluster_flags());
  TempDir dir;
  const std::string body = read_text(write_small_pillar(dir));
  const std::string doomed = "doomed";
  const std::string holder = upload_and_wait(cluster.proxy(), doomed, body);
  ASSERT_FALSE(holder.empty());
  ASSERT_EQ(post_until_applied(cluster.proxy(), doomed, move(1, 0.2f), 5s).status, 200u);

  // DELETE at an instance that does not hold the mesh: it asks the owner to hand it over
  // (mesh_moved until then), then removes it from the store.
  const Instance* elsewhere = nullptr;
  for (const Instance& i : cluster.instances()) {
    if (i.name != holder) elsewhere = &i;
  }
  HttpResult deleted;
  for (int attempt = 0; attempt < 100; ++attempt) {
    deleted = http_request(elsewhere->port, http::verb::delete_, "/api/meshes/" + doomed);
    if (deleted.status != 503) break;
    EXPECT_EQ(deleted.parsed()["error"]["code"], "mesh_moved") << deleted.body;
    std::this_thread::sleep_for(50ms);
  }
  EXPECT_EQ(deleted.status, 204u) << deleted.body;
  EXPECT_EQ(http_get(cluster.proxy(), "/api/meshes/" + doomed).status, 404u);
  EXPECT_EQ(metric_value(http_get(cluster.instance(holder).port, "/metrics").body,
                         "deformd_mesh_commands_total{mesh=\"" + doomed + "\"}"),
            -1);
  EXPECT_EQ(cluster.sql("SELECT count(*) FROM deformd.commands WHERE mesh_id = 'doomed'"), "0\n");

  // POST: stored, served by no one until a request reaches the instance the proxy picks.
  const HttpResult posted =
      http_request(cluster.proxy(), http::verb::post, "/api/meshes?format=off", body);
  ASSERT_EQ(posted.status, 201u) << posted.body;
  EXPECT_EQ(posted.parsed()["state"], "stored");
  const std::string posted_id = posted.parsed()["id"].get<std::string>();
  EXPECT_EQ(posted.location, "/api/meshes/" + posted_id);
  EXPECT_FALSE(wait_ready(cluster.proxy(), posted_id, 30s).empty());
}

// A claim waits for the store's round trips (here: for a lock on the meshes table), as does the
// mesh list. They run on the claims thread, so the instance's single I/O thread keeps answering
// everything else, HTTP and WebSocket, while an HTTP request and a WebSocket open wait for their
// claims and an HTTP and a WebSocket list for theirs.
TEST(Cluster, AClaimOrAListWaitingOnTheStoreHoldsUpNoOtherRequest) {
  std::vector<std::string> flags = cluster_flags();
  flags.insert(flags.end(), {"--io-threads", "1"});
  Cluster cluster(1, flags);
  const Instance& only = cluster.instances().front();
  TempDir dir;
  const std::string body = read_text(write_small_pillar(dir));
  // POSTs: stored, loaded by no one until a request for them.
  std::vector<std::string> ids;
  for (int k = 0; k < 2; ++k) {
    const HttpResult posted =
        http_request(only.port, http::verb::post, "/api/meshes?format=off", body);
    ASSERT_EQ(posted.status, 201u) << posted.body;
    ids.push_back(posted.parsed()["id"].get<std::string>());
  }
  WsClient opener(only.port), other(only.port), lister(only.port);
  ASSERT_EQ(opener.request({{"op", "hello"}, {"version", 2}})["op"], "hello");
  ASSERT_EQ(lister.request({{"op", "hello"}, {"version", 2}})["op"], "hello");
  std::thread locker([&] {
    cluster.sql(
        "BEGIN; LOCK TABLE deformd.meshes IN ACCESS EXCLUSIVE MODE; SELECT pg_sleep(3); COMMIT;");
  });
  for (int i = 0; i < 200; ++i) {
    const std::string held = cluster.sql(
        "SELECT count(*) FROM pg_locks WHERE relation = 'deformd.meshes'::regclass AND "
        "mode = 'AccessExclusiveLock' AND granted");
    if (held == "1\n") break;
    std::this_thread::sleep_for(10ms);
  }
  const auto locked_at = std::chrono::steady_clock::now();
  HttpResult claimed, listed;
  std::thread claimer([&] { claimed = http_get(only.port, "/api/meshes/" + ids[0]); });
  std::thread http_lister([&] { listed = http_get(only.port, "/api/meshes"); });
  opener.send(json{{"op", "open"}, {"mesh", ids[1]}, {"id", "o"}});
  lister.send(json{{"op", "list"}, {"id", "l"}});
  std::this_thread::sleep_for(300ms);  // both claims wait for the lock now
  const auto asked = std::chrono::steady_clock::now();
  EXPECT_EQ(http_get(only.port, "/healthz").status, 200u);
  EXPECT_EQ(other.request({{"op", "hello"}, {"version", 2}})["op"], "hello");
  const auto answered = std::chrono::steady_clock::now();
  EXPECT_LT(answered - asked, 1500ms) << "another request waited for the store";
  EXPECT_LT(answered - locked_at, 2500ms) << "the lock was gone before the answers came";
  // The claims end once the lock goes: both meshes are served here.
  claimer.join();
  http_lister.join();
  locker.join();
  EXPECT_EQ(claimed.status, 200u) << claimed.body;
  const auto listed_ids = [](const json& meshes) {
    std::set<std::string> out;
    for (const json& m : meshes) out.insert(m["id"].get<std::string>());
    return out;
  };
  ASSERT_EQ(listed.status, 200u) << listed.body;
  const std::set<std::string> stored = listed_ids(listed.parsed()["meshes"]);
  EXPECT_TRUE(stored.count(ids[0]) && stored.count(ids[1])) << listed.body;
  const json list = lister.read_json(10s);
  EXPECT_EQ(list["id"], "l") << list.dump();
  EXPECT_EQ(listed_ids(list["meshes"]), stored) << list.dump();
  const json opened = opener.read_json(10s);
  EXPECT_EQ(opened["id"], "o") << opened.dump();
  EXPECT_EQ(opened["ok"], true) << opened.dump();
}

TEST(Cluster, AKilledInstancesMeshesAnswerElsewhereWithEveryAcknowledgedEdit) {
  Cluster cluster(3, cluster_flags());
  TempDir dir;
  const std::string mesh_file = write_small_pillar(dir);
  const std::string body = read_text(mesh_file);
  const std::string id = "victim";
  const std::string first_owner = upload_and_wait(cluster.proxy(), id, body);
  ASSERT_FALSE(first_owner.empty());

  // A client edits through the proxy; every acknowledged revision is remembered.
  std::uint64_t acknowledged = 0;
  {
    WsClient ws(cluster.proxy(), "/ws?mesh=" + id);
    MeshView view;
    open_mesh(ws, view, id);
    for (int i = 0; i < 10; ++i) {
      const json reply = command(ws, view, move(static_cast<std::uint32_t>(1 + i % 4), 0.05f * i));
      ASSERT_EQ(reply.value("ok", false), true) << reply.dump();
      acknowledged = reply["revision"].get<std::uint64_t>();
    }
    ASSERT_EQ(kill(cluster.instance(first_owner).pid, SIGKILL), 0);
    // Its connection ends.
    const auto deadline = std::chrono::steady_clock::now() + 5s;
    while (ws.is_open() && std::chrono::steady_clock::now() < deadline) ws.read(200ms);
    EXPECT_FALSE(ws.is_open());
  }
  // Through the proxy the mesh answers again, on another instance, at the acknowledged revision.
  const auto killed = std::chrono::steady_clock::now();
  const HttpResult first = post_until_applied(cluster.proxy(), id, move(2, 0.9f), 10s);
  const double failover_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - killed).count();
  ASSERT_EQ(first.status, 200u) << first.body;
  EXPECT_EQ(first.parsed()["revision"], acknowledged + 1);
  EXPECT_LT(failover_s, 5.0);
  const std::string second_owner = first.header("x-deformd-instance");
  EXPECT_NE(second_owner, first_owner);
  std::printf("[ failover ] %.2f s from SIGKILL to the first applied command\n", failover_s);

  // A client that reconnects goes on from there.
  ASSERT_EQ(wait_ready(cluster.proxy(), id, 10s), second_owner);
  WsClient again(cluster.proxy(), "/ws?mesh=" + id);
  MeshView view;
  const json metadata = open_mesh(again, view, id);
  EXPECT_EQ(view.revision, acknowledged + 1);
  const json reply = command(again, view, move(3, 0.7f));
  EXPECT_EQ(reply.value("ok", false), true) << reply.dump();
  const std::uint64_t last = reply["revision"].get<std::uint64_t>();

  // Every acknowledged edit is in the stored log, once, and replays to the served positions.
  const HttpResult history = http_get(cluster.proxy(), "/api/meshes/" + id + "/history");
  ASSERT_EQ(history.status, 200u);
  std::istringstream lines(history.body);
  std::string line;
  std::uint64_t expected = 1;
  while (std::getline(lines, line)) {
    EXPECT_EQ(json::parse(line)["revision"], expected) << line;
    ++expected;
  }
  EXPECT_EQ(expected - 1, last);
  EXPECT_EQ(applied_positions(dir, mesh_file, history.body),
            downloaded_positions(cluster.proxy(), id));
  EXPECT_EQ(view.positions, downloaded_positions(cluster.proxy(), id));
  // The store's key is (mesh, revision): each revision has one row, written by whichever owner
  // held the lease then.
  EXPECT_EQ(cluster.sql("SELECT count(*), count(DISTINCT revision), min(revision), max(revision) "
                        "FROM deformd.commands WHERE mesh_id = 'victim'"),
            std::to_string(last) + "|" + std::to_string(last) + "|1|" + std::to_string(last) +
                "\n");
  EXPECT_EQ(cluster.sql("SELECT string_agg(DISTINCT written_by, ',' ORDER BY written_by) FROM "
                        "deformd.commands WHERE mesh_id = 'victim'"),
            std::min(first_owner, second_owner) + "," + std::max(first_owner, second_owner) +
                "\n");
  EXPECT_NE(cluster.sql("SELECT pg_get_constraintdef(oid) FROM pg_constraint WHERE conrelid = "
                        "'deformd.commands'::regclass AND contype = 'p'")
                .find("PRIMARY KEY (mesh_id, revision)"),
            std::string::npos);
}

TEST(Cluster, APausedOwnerPastItsLeaseCannotWriteAndItsClientsAreSentOn) {
  Cluster cluster(3, cluster_flags());
  TempDir dir;
  const std::string body = read_text(write_small_pillar(dir));
  const std::string id = "paused";
  const std::string owner_name = upload_and_wait(cluster.proxy(), id, body);
  ASSERT_FALSE(owner_name.empty());
  const Instance& owner = cluster.instance(owner_name);
  const Instance* other = nullptr;
  for (const Instance& i : cluster.instances()) {
    if (i.name != owner_name) other = &i;
  }

  // A client connected to the owner (directly: the proxy would keep sending it there).
  WsClient stale_client(owner.port, "/ws?mesh=" + id);
  MeshView stale_view;
  open_mesh(stale_client, stale_view, id);
  const json before = command(stale_client, stale_view, move(1, 0.3f));
  ASSERT_EQ(before.value("ok", false), true) << before.dump();

  // Paused past its lease; another instance takes the mesh over and edits it.
  ASSERT_EQ(kill(owner.pid, SIGSTOP), 0);
  std::this_thread::sleep_for(std::chrono::milliseconds(static_cast<int>(lease_seconds * 1000)) +
                              500ms);
  const HttpResult taken = post_until_applied(other->port, id, move(2, 0.4f), 10s);
  ASSERT_EQ(taken.status, 200u) << taken.body;
  EXPECT_EQ(taken.header("x-deformd-instance"), other->name);
  const std::uint64_t taken_revision = taken.parsed()["revision"].get<std::uint64_t>();
  EXPECT_EQ(taken_revision, 2u);

  // Woken up, the stale owner's next command is refused, and its client is sent on: the
  // connection closes (1012, to reconnect) or the command is answered mesh_moved.
  ASSERT_EQ(kill(owner.pid, SIGCONT), 0);
  stale_client.send(json(move(3, 0.8f)));
  bool refused = false;
  const auto deadline = std::chrono::steady_clock::now() + 5s;
  while (std::chrono::steady_clock::now() < deadline) {
    const auto m = stale_client.read(500ms);
    if (!m) {
      if (!stale_client.is_open()) {
        refused = true;
        break;
      }
      continue;
    }
    if (m->binary) {
      ADD_FAILURE() << "a frame from the stale owner";
      continue;
    }
    const json j = m->parsed();
    if (j.value("type", "") == "reply" && j.value("ok", false)) {
      ADD_FAILURE() << "the stale owner applied a command: " << j.dump();
    }
    if (j.contains("error")) {
      EXPECT_EQ(j["error"]["code"], "mesh_moved") << j.dump();
      refused = true;
      break;
    }
  }
  EXPECT_TRUE(refused);
  // Nothing of the stale owner after the takeover: the log has the takeover's revision, by the
  // new owner, and nothing after it.
  EXPECT_EQ(cluster.sql("SELECT revision, written_by FROM deformd.commands WHERE mesh_id = "
                        "'paused' ORDER BY revision"),
            "1|" + owner_name + "\n2|" + other->name + "\n");
  EXPECT_NE(cluster.log_of(owner).find("mesh paused no longer served here"), std::string::npos);
  // A client reconnecting through the proxy lands on whichever instance now holds the mesh, at
  // the takeover's revision.
  const std::string landed = wait_ready(cluster.proxy(), id, 20s);
  ASSERT_FALSE(landed.empty());
  WsClient ws(cluster.proxy(), "/ws?mesh=" + id);
  MeshView view;
  open_mesh(ws, view, id);
  EXPECT_EQ(view.revision, taken_revision);
  const json next = command(ws, view, move(4, 0.2f));
  EXPECT_EQ(next.value("ok", false), true) << next.dump();
}

TEST(Cluster, TheLoadToolRunsThroughTheProxy) {
  Cluster cluster(3, cluster_flags());
  TempDir dir;
  const std::string mesh = write_small_pillar(dir);
  const auto [status, out] = run(std::string(DEFORMD_BINARY) + " load --url ws://127.0.0.1:" +
                                 std::to_string(cluster.proxy()) + "/ws --upload " + mesh +
                                 " --mesh loaded --meshes 3 --clients 3 --watchers 3 --duration "
                                 "2 --rate 30 --json 2>&1");
  ASSERT_EQ(status, 0) << out;
  // The summary is the last line.
  std::string last_line = out.substr(0, out.find_last_not_of('\n') + 1);
  last_line = last_line.substr(last_line.rfind('\n') + 1);
  const json summary = json::parse(last_line);
  EXPECT_EQ(summary["errors"], 0) << out;
  EXPECT_EQ(summary["consistent"], true) << out;
  EXPECT_GT(summary["commands"].get<int>(), 0);
}

}  // namespace
}  // namespace deformd::test
