#include "server/cluster.hpp"

#include "protocol/model_options.hpp"
#include "server/context.hpp"
#include "server/pg_store.hpp"

namespace deformd::server {
namespace {

/// What the lease owner records of its mesh, as a summary state.
std::string listed_state(const std::string& stored_state) {
  if (stored_state == "loading") return "precomputing";
  return stored_state;  // ready, failed, stored
}

/// Evicts the held mesh `id` (its lease of `epoch` is lost, or another instance wants it: then
/// the eviction gives the lease back, or this does when no entry holds it).
void give_up(ServerContext& c, const std::string& id, std::uint64_t epoch, bool wanted) {
  std::lock_guard claiming(c.claim_mutex);
  const auto entry = c.registry.find(id);
  if (entry && c.registry.remove_if(id, entry.get())) {
    entry->evict(wanted ? "another instance asked for it"
                        : "its lease was lost (taken by another instance, or expired)");
  } else if (wanted) {
    c.shared_store->release(id, epoch);
  }
}

}  // namespace

ModelOptions stored_options(const StoredMesh& meta) {
  ModelOptions options;
  for (const auto& [name, value] : meta.options) {
    if (auto problem = protocol::set_model_option(options, name, value)) {
      throw StorageError("mesh " + meta.id + ": stored option " + *problem);
    }
  }
  return options;
}

protocol::Result<std::shared_ptr<MeshEntry>> find_mesh(ServerContext& c, const std::string& id,
                                                       std::shared_ptr<Mesh> parsed) {
  using Found = protocol::Result<std::shared_ptr<MeshEntry>>;
  if (auto entry = c.registry.find(id)) return entry;
  const auto unknown = [&] {
    return Found(protocol::make_error(protocol::error_code::unknown_mesh, "no mesh " + id));
  };
  if (!c.shared_store || c.stopping) return unknown();
  // One claim at a time: two requests for the same mesh make one entry.
  std::lock_guard claiming(c.claim_mutex);
  if (auto entry = c.registry.find(id)) return entry;
  try {
    std::optional<StoredMesh> meta = c.storage->find(id);
    if (!meta) return unknown();
    const ModelOptions options = stored_options(*meta);
    const Claim claim = c.shared_store->acquire(id);
    if (!claim.taken) {
      return Found(protocol::make_error(
          mesh_moved, "mesh " + id + " is served by instance " + claim.holder +
                          ", which was asked to hand it over; retry"));
    }
    auto entry = std::make_shared<MeshEntry>(
        c, id, meta->source, meta->fingerprint, meta->vertices, meta->faces,
        c.storage->open(*meta, c.snapshot_policy(), claim.epoch));
    if (auto error = entry->reserve_memory(options)) {
      c.shared_store->release(id, claim.epoch);
      return Found(*error);
    }
    if (auto error = c.registry.insert(entry)) {
      c.shared_store->release(id, claim.epoch);
      return Found(*error);
    }
    log_line("mesh " + id + ": " + std::to_string(meta->vertices) + " vertices (" +
             meta->source + ", shared store, lease epoch " + std::to_string(claim.epoch) +
             "); restoring");
    entry->start_recovery(options, std::move(parsed));
    return entry;
  } catch (const std::exception& e) {
    log_line("error: mesh " + id + " could not be claimed: " + e.what());
    return Found(protocol::make_error(storage_failed,
                                      "mesh " + id + ": the shared store failed: " + e.what()));
  }
}

bool claims_from_store(ServerContext& c, const std::string& id) {
  return c.shared_store && !c.stopping && !c.registry.find(id);
}

std::optional<protocol::Error> delete_stored_mesh(ServerContext& c, const std::string& id) {
  std::lock_guard claiming(c.claim_mutex);
  try {
    if (!c.storage->find(id)) {
      return protocol::make_error(protocol::error_code::unknown_mesh, "no mesh " + id);
    }
    const Claim claim = c.shared_store->acquire(id);
    if (!claim.taken) {
      return protocol::make_error(mesh_moved, "mesh " + id + " is served by instance " +
                                                  claim.holder +
                                                  ", which was asked to hand it over; retry");
    }
    c.storage->remove_mesh(id);
    return std::nullopt;
  } catch (const std::exception& e) {
    return protocol::make_error(storage_failed,
                                "mesh " + id + ": the shared store failed: " + e.what());
  }
}

nlohmann::json mesh_list_json(ServerContext& c) {
  nlohmann::json meshes = nlohmann::json::array();
  if (!c.shared_store) {
    for (const auto& entry : c.registry.list()) meshes.push_back(entry->summary());
    return meshes;
  }
  for (const StoredListing& l : c.shared_store->list()) {
    protocol::MeshSummary m;
    m.id = l.meta.id;
    m.state = listed_state(l.state);
    m.progress = m.state == "precomputing" ? 0 : 1;
    m.vertices = l.meta.vertices;
    m.faces = l.meta.faces;
    m.revision = l.revision;
    m.source = l.meta.source;
    m.stored = true;
    nlohmann::json j = protocol::mesh_summary_json(m);
    j.erase("clients");  // known only to the owner
    j.erase("control_points");
    if (!l.owner.empty()) j["instance"] = l.owner;
    meshes.push_back(std::move(j));
  }
  return meshes;
}

void start_cluster(ServerContext& c) {
  c.shared_store->start_renewals([&c](const std::string& id, std::uint64_t epoch, bool wanted) {
    // On the renewal thread: the eviction itself runs on the mesh's strand.
    try {
      give_up(c, id, epoch, wanted);
    } catch (const std::exception& e) {
      log_line("error: mesh " + id + ": " + e.what());
    }
  });
}

}  // namespace deformd::server
