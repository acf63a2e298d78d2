#pragma once
// An instance of a cluster (--store-url, docs/SCALING.md): meshes are claimed from the shared
// store on the first request for them, served while this instance holds their lease, and given
// up when the lease is lost or another instance asks for the mesh.

#include <memory>
#include <string>

#include <nlohmann/json.hpp>

#include "protocol/error.hpp"
#include "server/mesh_registry.hpp"

namespace deformd::server {

struct ServerContext;

/// Model options from what a store recorded (model_option_values). Throws StorageError.
ModelOptions stored_options(const StoredMesh& meta);

/// The mesh `id` as a request about it needs it. Held here: at once. With a shared store and not
/// held: claimed (its lease taken, its restore from the store started on the precompute lane;
/// it answers precomputing meanwhile). Errors: unknown_mesh (not held, not stored), mesh_moved
/// (another live instance holds it; it was asked to hand it over: retry), storage_failed.
/// Blocks for the store's round trips when it claims (a few milliseconds on a local network):
/// the HTTP routes and WebSocket sessions call it on c.claims then (claims_from_store).
/// `parsed`: the stored file's mesh as the caller has just read it (a PUT that stored it): a
/// claim's restore precomputes from it instead of reading the file from the store again.
protocol::Result<std::shared_ptr<MeshEntry>> find_mesh(ServerContext& c, const std::string& id,
                                                       std::shared_ptr<Mesh> parsed = nullptr);

/// Whether find_mesh(c, id) would go to the shared store: a cluster, and the mesh not held here.
/// Callers then run it on c.claims, not on an I/O thread.
bool claims_from_store(ServerContext& c, const std::string& id);

/// DELETE of a mesh this instance does not hold, with a shared store: removed from the store
/// when its lease can be taken (without loading it). Errors: unknown_mesh, mesh_moved (another
/// live instance holds it: it was asked to hand it over), storage_failed. nullopt: removed.
std::optional<protocol::Error> delete_stored_mesh(ServerContext& c, const std::string& id);

/// GET /api/meshes and the WebSocket list: the held meshes' summaries; with a shared store every
/// stored mesh (the same through every instance): a held one as its owner last recorded it
/// ("instance" names the owner), one nobody holds as state "stored". Throws StorageError.
nlohmann::json mesh_list_json(ServerContext& c);

/// With a shared store: stores the command line's meshes (or the demo meshes) when they are not
/// stored yet (loaded on their first request, as every stored mesh) and starts the lease
/// renewals. Meshes whose lease is lost are evicted; those another instance asks for are
/// evicted and their lease given back.
void start_cluster(ServerContext& c);

}  // namespace deformd::server
