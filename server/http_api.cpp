#include "server/http_api.hpp"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <limits>
#include <map>
#include <optional>
#include <utility>

#include <boost/asio/post.hpp>
#include <nlohmann/json.hpp>

#include "core/mesh_io.hpp"
#include "protocol/client_message.hpp"
#include "protocol/command_json.hpp"
#include "protocol/crc32c.hpp"
#include "protocol/frames.hpp"
#include "protocol/glb.hpp"
#include "protocol/messages.hpp"
#include "protocol/number_text.hpp"
#include "protocol/wire_form.hpp"
#include "server/cluster.hpp"
#include "server/http_download.hpp"
#include "server/http_text.hpp"
#include "server/request_id.hpp"

namespace deformd::server {
namespace {

using nlohmann::json;
namespace http = boost::beast::http;
namespace net = boost::asio;
namespace fs = std::filesystem;
namespace ec = protocol::error_code;
namespace sc = protocol::session_error_code;

constexpr std::uintmax_t max_static_file_bytes = std::uintmax_t{64} << 20;

const char* builtin_page = R"(<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>deformd</title></head>
<body style="font-family: sans-serif; max-width: 40em; margin: 2em auto">
<h1>deformd</h1>
<p>The browser editor is not built (run <code>npm run build</code> in <code>web_client/</code>,
or start the server with <code>--web-root DIR</code>).</p>
<p>HTTP API: <a href="/api/meshes">/api/meshes</a>, <a href="/healthz">/healthz</a>,
<a href="/metrics">/metrics</a>. WebSocket: <code>/ws</code>. See
<code>protocol/PROTOCOL.md</code>.</p>
</body></html>
)";

HttpResponse text_response(unsigned status, std::string body, std::string_view content_type,
                           unsigned version) {
  HttpResponse res{static_cast<http::status>(status), version};
  res.set(http::field::server, "deformd " DEFORMD_VERSION);
  res.set(http::field::content_type, content_type);
  res.body() = std::move(body);
  res.prepare_payload();
  return res;
}

HttpResponse json_response(unsigned status, const json& body, unsigned version) {
  return text_response(status, body.dump(-1, ' ', false, json::error_handler_t::replace),
                       "application/json", version);
}

HttpResponse method_not_allowed(std::string_view allow, unsigned version) {
  HttpResponse res = error_response(
      protocol::make_error(sc::method_not_allowed, "allowed: " + std::string(allow)), version);
  res.set(http::field::allow, allow);
  return res;
}

std::optional<MeshFormat> format_of_content_type(std::string_view content_type) {
  static const std::map<std::string, MeshFormat, std::less<>> types{
      {"model/obj", MeshFormat::obj},         {"text/x-obj", MeshFormat::obj},
      {"model/x-off", MeshFormat::off},       {"model/off", MeshFormat::off},
      {"application/x-off", MeshFormat::off}, {"model/x-ply", MeshFormat::ply},
      {"model/ply", MeshFormat::ply},         {"application/x-ply", MeshFormat::ply},
      {"model/stl", MeshFormat::stl},         {"application/sla", MeshFormat::stl},
      {"model/x.stl-binary", MeshFormat::stl}};
  const auto it = types.find(media_type(content_type));
  if (it == types.end()) return std::nullopt;
  return it->second;
}

std::string_view content_type_of_file(const fs::path& path) {
  static const std::map<std::string, std::string_view, std::less<>> types{
      {".html", "text/html; charset=utf-8"},
      {".js", "text/javascript; charset=utf-8"},
      {".mjs", "text/javascript; charset=utf-8"},
      {".css", "text/css; charset=utf-8"},
      {".json", "application/json"},
      {".map", "application/json"},
      {".svg", "image/svg+xml"},
      {".png", "image/png"},
      {".jpg", "image/jpeg"},
      {".ico", "image/x-icon"},
      {".wasm", "application/wasm"},
      {".txt", "text/plain; charset=utf-8"},
      {".obj", "model/obj"},
      {".off", "model/x-off"},
      {".ply", "model/x-ply"},
      {".stl", "model/stl"}};
  const auto it = types.find(lower_ascii(path.extension().string()));
  return it == types.end() ? std::string_view("application/octet-stream") : it->second;
}

/// 64-bit FNV-1a.
std::uint64_t fnv1a(std::string_view bytes, std::uint64_t hash = 0xcbf29ce484222325ULL) {
  for (unsigned char c : bytes) hash = (hash ^ c) * 0x100000001b3ULL;
  return hash;
}

/// True when `path` lies inside `root` (both canonical).
bool is_within(const fs::path& root, const fs::path& path) {
  auto r = root.begin();
  auto p = path.begin();
  for (; r != root.end(); ++r, ++p) {
    if (p == path.end() || *r != *p) return false;
  }
  return true;
}

void serve_static(ServerContext& context, const HttpRequest& req, std::string_view path,
                  const Respond& respond) {
  const unsigned v = req.version();
  const auto not_found = [&] {
    respond(error_response(protocol::make_error(sc::not_found, "no such path"), v));
  };
  const auto decoded = percent_decode(path, false);
  if (!decoded || decoded->find('\0') != std::string::npos ||
      decoded->find('\\') != std::string::npos || decoded->empty() || decoded->front() != '/') {
    return not_found();
  }
  for (std::size_t start = 1; start <= decoded->size();) {
    const std::size_t end = std::min(decoded->find('/', start), decoded->size());
    const std::string_view segment = std::string_view(*decoded).substr(start, end - start);
    // No dot files or folders (.env, .git/...), and so no "." or ".." either.
    if (!segment.empty() && segment.front() == '.') return not_found();
    start = end + 1;
  }
  const bool root_page = *decoded == "/" || *decoded == "/index.html";
  if (context.web_root.empty()) {
    if (root_page) return respond(text_response(200, builtin_page, "text/html; charset=utf-8", v));
    return not_found();
  }
  std::string relative = decoded->substr(1);
  if (relative.empty() || relative.back() == '/') relative += "index.html";
  std::error_code error;
  const fs::path root = fs::weakly_canonical(context.web_root, error);
  const fs::path file = fs::weakly_canonical(context.web_root / relative, error);
  if (error || !is_within(root, file) || !fs::is_regular_file(file, error)) {
    if (root_page) return respond(text_response(200, builtin_page, "text/html; charset=utf-8", v));
    return not_found();
  }
  const auto size = fs::file_size(file, error);
  if (error || size > max_static_file_bytes) return not_found();
  std::ifstream in(file, std::ios::binary);
  std::string body(static_cast<std::size_t>(size), '\0');
  if (!in.read(body.data(), static_cast<std::streamsize>(size))) return not_found();
  respond(text_response(200, std::move(body), content_type_of_file(file), v));
}

/// Reads an upload's mesh within the server's limits, holding the read's memory (4 bytes per
/// byte read) from --max-memory while it runs: too_large over a limit or the budget, bad_mesh for
/// a file that does not parse.
protocol::Result<Mesh> read_upload(ServerContext& context, const std::string& id, MeshFormat format,
                                   const std::string& body) {
  MeshLimits limits;
  limits.max_bytes = context.options.max_upload_bytes;
  limits.max_vertices = context.options.max_vertices;
  limits.max_coordinate = max_model_coordinate;
  // Reading holds the mesh's arrays and the reader's: at most this many bytes per byte read.
  constexpr std::size_t read_bytes_per_byte = 4;
  const std::size_t read_bytes = read_bytes_per_byte * body.size();
  if (!context.memory.try_reserve(MemoryUse::meshes, read_bytes)) {
    return protocol::make_error(ec::too_large, "reading an upload of " +
                                                   std::to_string(body.size()) +
                                                   " bytes does not fit in --max-memory now");
  }
  // Given back once reading ends, or if reading throws.
  struct Release {
    MemoryBudget& memory;
    std::size_t bytes;
    ~Release() { memory.release(MemoryUse::meshes, bytes); }
  } release_read{context.memory, read_bytes};
  try {
    return read_mesh(body, format, "upload " + id, limits);
  } catch (const MeshError& e) {
    // tests/server/http_test.cpp checks that an upload over the limits gets too_large.
    const bool over = e.kind() == MeshError::Kind::over_limit;
    return protocol::make_error(over ? std::string_view(ec::too_large) : sc::bad_mesh, e.what());
  }
}

/// What the data directory records of an upload (storage.hpp).
StoredMesh upload_record(const std::string& id, MeshFormat format, const std::string& body,
                         std::uint64_t fingerprint, const Mesh& mesh, const ModelOptions& options) {
  StoredMesh meta;
  meta.id = id;
  meta.source = "upload";
  meta.format = mesh_format_name(format);
  meta.mesh_crc32c = protocol::crc32c(body);
  meta.mesh_bytes = body.size();
  meta.fingerprint = fingerprint;
  meta.vertices = mesh.vertex_count();
  meta.faces = mesh.face_count();
  meta.options = protocol::model_option_values(options);
  return meta;
}

/// An upload in a cluster (read and checked): stored in the shared store (201 promises it is
/// committed). A PUT, which the proxy routed here by its id, is claimed at once (its precompute
/// starts here); a POST's mesh is loaded by the instance that gets the first request for it.
void share_upload(ServerContext& context, const StoredMesh& meta, const std::string& body,
                  Mesh&& mesh, bool put, unsigned v, const Respond& respond) {
  StoredMesh existing;
  bool created = false;
  try {
    created = context.storage->create_mesh(meta, body, &existing);
  } catch (const std::exception& e) {
    log_line(std::string("error: upload ") + meta.id + " not stored: " + e.what());
    return respond(error_response(
        protocol::make_error(storage_failed,
                             std::string("the upload could not be stored: ") + e.what()),
        v));
  }
  if (!created && existing.fingerprint != meta.fingerprint) {
    return respond(error_response(
        protocol::make_error(sc::mesh_exists,
                             "mesh " + meta.id + " exists with other content; DELETE it first"),
        v));
  }
  log_line("mesh " + meta.id + " uploaded to the shared store: " + std::to_string(meta.vertices) +
           " vertices, " + std::to_string(meta.faces) + " faces (" + meta.format + ", " +
           std::to_string(body.size()) + " bytes)");
  json summary;
  if (put) {
    // This instance takes the mesh: its restore precomputes from the mesh read above (the
    // file just stored) instead of reading it from the store again.
    auto found = find_mesh(context, meta.id, std::make_shared<Mesh>(std::move(mesh)));
    if (!found.ok()) return respond(error_response(found.error(), v));
    summary = found.value()->summary();
  } else {
    protocol::MeshSummary m;
    m.id = meta.id;
    m.state = "stored";
    m.vertices = meta.vertices;
    m.faces = meta.faces;
    m.source = meta.source;
    m.stored = true;
    summary = protocol::mesh_summary_json(m);
    summary.erase("clients");
    summary.erase("control_points");
  }
  HttpResponse res = json_response(created ? 201 : 200, summary, v);
  res.set(http::field::location, "/api/meshes/" + meta.id);
  respond(std::move(res));
}

/// Reads an upload's mesh, registers it, stores it (201 promises the file is fsync'd in the data
/// directory) and starts its precompute. Runs on the upload lane.
void store_upload(ServerContext& context, const std::string& id, MeshFormat format,
                  const ModelOptions& options, std::uint64_t fingerprint, const std::string& body,
                  bool put, unsigned v, const Respond& respond) {
  const auto start = std::chrono::steady_clock::now();
  protocol::Result<Mesh> read = read_upload(context, id, format, body);
  if (!read.ok()) return respond(error_response(read.error(), v));
  Mesh mesh = std::move(read).value();
  const double load_ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  const StoredMesh meta = upload_record(id, format, body, fingerprint, mesh, options);
  if (context.shared_store) {
    return share_upload(context, meta, body, std::move(mesh), put, v, respond);
  }
  auto store = context.make_store(meta);
  auto entry = std::make_shared<MeshEntry>(context, id, "upload", fingerprint, mesh.vertex_count(),
                                           mesh.face_count(), store);
  if (auto error = entry->reserve_memory(options)) {
    log_line("upload " + id + " refused: " + error->message);
    return respond(error_response(*error, v));
  }
  if (auto error = context.registry.insert(entry)) {
    // Another upload took the id meanwhile: same content answers 200, as above.
    auto existing = context.registry.find(id);
    if (existing && existing->fingerprint() == fingerprint) {
      respond(json_response(200, existing->summary(), v));
    } else {
      respond(error_response(*error, v));
    }
    return;
  }
  if (store) {
    // 201 promises the mesh is stored: the file, fsync'd and renamed into place, first.
    try {
      if (!context.storage->create_mesh(meta, body, nullptr)) {
        throw StorageError("mesh " + id + ": a stored mesh has this id");
      }
    } catch (const StorageError& e) {
      context.registry.remove(id);
      log_line(std::string("error: upload ") + id + " not stored: " + e.what());
      return respond(error_response(
          protocol::make_error(storage_failed,
                               std::string("the upload could not be stored: ") + e.what()),
          v));
    }
  }
  log_line("mesh " + id + " uploaded: " + std::to_string(mesh.vertex_count()) + " vertices, " +
           std::to_string(mesh.face_count()) + " faces (" + std::string(mesh_format_name(format)) +
           ", " + std::to_string(body.size()) + " bytes); precomputing");
  entry->start_precompute(std::move(mesh), options, load_ms);
  HttpResponse res = json_response(201, entry->summary(), v);
  res.set(http::field::location, "/api/meshes/" + id);
  respond(std::move(res));
}

/// An upload's format (PROTOCOL.md 3): a mesh Content-Type names it, and ?format= may repeat it;
/// application/octet-stream needs ?format=. Anything else (no type, text/plain, form types: what
/// a cross-site page may send without asking) is refused with bad_format.
protocol::Result<MeshFormat> upload_format(
    const HttpRequest& req, const std::vector<std::pair<std::string, std::string>>& query) {
  const auto refuse = [](std::string message) {
    return protocol::Result<MeshFormat>(protocol::make_error(sc::bad_format, std::move(message)));
  };
  std::string format_param;
  for (const auto& [name, value] : query) {
    if (name == "format") format_param = value;
  }
  std::optional<MeshFormat> query_format;
  if (!format_param.empty()) {
    query_format = parse_mesh_format(format_param);
    if (!query_format) return refuse("format: expected obj, off, ply or stl");
  }
  const std::string_view content_type = req[http::field::content_type];
  if (media_type(content_type) == "application/octet-stream") {
    if (!query_format)
      return refuse("Content-Type application/octet-stream needs ?format=obj|off|ply|stl");
    return *query_format;
  }
  const std::optional<MeshFormat> format = format_of_content_type(content_type);
  if (!format) {
    return refuse(
        "an upload needs a mesh Content-Type (model/obj, model/x-off, model/x-ply, "
        "model/stl) or application/octet-stream with ?format=; got " +
        (content_type.empty() ? std::string("none") : "\"" + protocol::shown(content_type) + "\""));
  }
  if (query_format && *query_format != *format) {
    return refuse("?format=" + format_param + " contradicts the Content-Type");
  }
  return *format;
}

/// What makes two uploads the same: the format, the other query parameters (sorted) and the
/// body. A PUT of the same fingerprint under an existing id answers 200.
std::uint64_t upload_fingerprint(MeshFormat format,
                                 const std::vector<std::pair<std::string, std::string>>& query,
                                 std::string_view body) {
  std::vector<std::pair<std::string, std::string>> sorted = query;
  std::sort(sorted.begin(), sorted.end());
  std::string canonical(mesh_format_name(format));
  for (const auto& [name, value] : sorted) {
    if (name != "format") canonical += "&" + name + "=" + value;
  }
  return fnv1a(body, fnv1a(canonical));
}

/// POST /api/meshes or PUT /api/meshes/{put_id}: checks the format, the model options, the id
/// and --max-meshes here, then reads the mesh on the upload lane (store_upload), never on the
/// threads that apply commands (PROTOCOL.md 4).
void upload(ServerContext& context, HttpRequest&& req, std::optional<std::string> put_id,
            const std::vector<std::pair<std::string, std::string>>& query, Respond respond) {
  const unsigned v = req.version();
  auto fail = [&](const protocol::Error& error) { respond(error_response(error, v)); };
  const auto format = upload_format(req, query);
  if (!format.ok()) return fail(format.error());
  auto options = protocol::parse_model_query(query, {"format"});
  if (!options.ok()) return fail(options.error());
  const std::uint64_t fingerprint = upload_fingerprint(format.value(), query, req.body());
  if (put_id) {
    if (auto existing = context.registry.find(*put_id)) {
      if (existing->fingerprint() == fingerprint) {
        return respond(json_response(200, existing->summary(), v));
      }
      return fail(protocol::make_error(
          sc::mesh_exists, "mesh " + *put_id + " exists with other content; DELETE it first"));
    }
  }
  if (context.registry.list().size() >= context.options.max_meshes) {
    return fail(protocol::make_error(
        sc::too_many_meshes,
        "the server holds --max-meshes " + std::to_string(context.options.max_meshes)));
  }
  const std::string id = put_id ? *put_id : context.registry.new_id();
  const bool put = put_id.has_value();
  context.uploads.post(id, [&context, id, put, format = format.value(),
                            options = std::move(options).value(), fingerprint,
                            body = std::make_shared<std::string>(std::move(req.body())), v,
                            respond = std::move(respond)](bool stopping) {
    if (stopping) {
      return respond(error_response(protocol::make_error(ec::busy, "the server is stopping"), v));
    }
    try {
      store_upload(context, id, format, options, fingerprint, *body, put, v, respond);
    } catch (const std::exception& e) {
      log_line("error: upload " + id + " failed: " + e.what());
      respond(error_response(
          protocol::make_error(std::string_view(ec::internal), "the upload could not be stored"),
          v));
    }
  });
}

void post_commands(ServerContext& context, const std::shared_ptr<MeshEntry>& entry,
                   const HttpRequest& req, Respond respond) {
  const auto received = std::chrono::steady_clock::now();
  const unsigned v = req.version();
  // JSON only: a cross-site page can send text/plain or a form without asking (no preflight).
  if (media_type(req[http::field::content_type]) != "application/json") {
    return respond(error_response(
        protocol::make_error(sc::bad_format, "commands need Content-Type: application/json"), v));
  }
  protocol::CommandLimits limits;
  limits.max_text_bytes = context.options.max_upload_bytes;
  protocol::CommandBatch parsed = protocol::parse_command_body(req.body(), limits);
  if (parsed.error) {
    json error = protocol::error_json(*parsed.error, parsed.request_id);
    if (parsed.error_index) error["error"]["index"] = *parsed.error_index;
    return respond(json_response(http_status_of(parsed.error->code), error, v));
  }
  const bool batch = parsed.batch;
  if (batch && parsed.commands.empty()) return respond(json_response(200, json::array(), v));
  std::vector<protocol::ParsedCommand> commands = std::move(parsed.commands);
  auto done = [batch, v, respond](std::vector<json> replies) {
    for (json& reply : replies)
      reply = protocol::wire_message(std::move(reply), protocol::WireForm::http);
    if (batch) return respond(json_response(200, json(std::move(replies)), v));
    const json& reply = replies.front();
    const unsigned status =
        reply.contains("error") ? http_status_of(reply["error"]["code"].get<std::string>()) : 200;
    respond(json_response(status, reply, v));
  };
  if (auto error = entry->submit(std::move(commands), nullptr, std::move(done), received)) {
    context.metrics.commands_error.fetch_add(1);
    if (error->code == ec::busy) context.metrics.commands_busy.fetch_add(1);
    respond(error_response(*error, v));
  }
}

/// A download: ETag from the bytes shown, 304 when If-None-Match names it, gzip when asked for,
/// a file name (http_download.hpp).
/// A download format: its query name, media type and writer.
struct DownloadFormat {
  std::string_view name;
  std::string_view type;
  std::string (*write)(const Mesh&);
};

const std::vector<DownloadFormat>& download_formats() {
  static const std::vector<DownloadFormat> formats{
      {"obj", "model/obj", [](const Mesh& m) { return write_mesh(m, MeshFormat::obj); }},
      {"ply", "model/x-ply", [](const Mesh& m) { return write_mesh(m, MeshFormat::ply); }},
      {"off", "model/x-off", [](const Mesh& m) { return write_mesh(m, MeshFormat::off); }},
      {"glb", "model/gltf-binary", &protocol::write_glb},
  };
  return formats;
}

HttpResponse download_response(const std::string& mesh, MeshEntry::Export file,
                               const DownloadFormat& format, const HttpRequest& req) {
  const unsigned v = req.version();
  const std::string_view format_name = format.name;
  const bool gzip = accepts_gzip(req[http::field::accept_encoding]);
  const std::string etag =
      download_etag(mesh, file.revision, format_name, protocol::crc32c(file.bytes), gzip);
  const std::string_view type = format.type;
  HttpResponse res;
  if (if_none_match_matches(req[http::field::if_none_match], etag)) {
    res = HttpResponse(http::status::not_modified, v);
    res.set(http::field::server, "deformd " DEFORMD_VERSION);
  } else {
    res = text_response(200, gzip ? gzip_compress(file.bytes) : std::move(file.bytes), type, v);
    if (gzip) res.set(http::field::content_encoding, "gzip");
    res.set(http::field::content_disposition,
            download_disposition(mesh, file.revision, format_name));
  }
  res.set(http::field::etag, etag);
  res.set(http::field::vary, "Accept-Encoding");
  res.set(http::field::cache_control, "no-cache");  // revalidate: the mesh changes with every edit
  res.set("X-Deformd-Revision", std::to_string(file.revision));
  return res;
}

void export_mesh(const std::shared_ptr<MeshEntry>& entry,
                 const std::vector<std::pair<std::string, std::string>>& query,
                 const HttpRequest& req, Respond respond) {
  const unsigned v = req.version();
  std::string name = "obj";
  std::optional<std::uint64_t> revision;
  for (const auto& [key, value] : query) {
    if (key == "format") {
      name = value;
    } else if (key == "revision") {
      revision = parse_download_revision(value);
      if (!revision) {
        return respond(error_response(
            protocol::make_error(ec::bad_argument,
                                 "revision: expected a decimal unsigned integer below 2^64"),
            v));
      }
    } else {
      return respond(
          error_response(protocol::make_error(ec::bad_argument,
                                              "unknown query parameter (only format and revision)"),
                         v));
    }
  }
  const auto& formats = download_formats();
  const auto format = std::find_if(formats.begin(), formats.end(),
                                   [&](const DownloadFormat& f) { return f.name == name; });
  if (format == formats.end()) {
    return respond(error_response(
        protocol::make_error(ec::bad_argument, "format: expected obj, ply, off or glb"), v));
  }
  // The headers the answer depends on, kept: the request is gone when the export is done.
  HttpRequest headers(req.method(), req.target(), v);
  for (const auto field : {http::field::accept_encoding, http::field::if_none_match}) {
    if (req.count(field)) headers.set(field, req[field]);
  }
  entry->export_mesh(
      revision, format->write,
      [mesh = entry->id(), format = *format, headers = std::move(headers),
       respond](protocol::Result<MeshEntry::Export> file) {
        if (!file.ok()) return respond(error_response(file.error(), headers.version()));
        try {
          respond(download_response(mesh, std::move(file).value(), format, headers));
        } catch (const std::exception& e) {
          log_line("error: mesh " + mesh + ": download failed: " + e.what());
          respond(error_response(protocol::make_error(ec::internal, e.what()), headers.version()));
        }
      });
}

}  // namespace

unsigned http_status_of(std::string_view code) {
  static const std::map<std::string, unsigned, std::less<>> statuses{{"bad_json", 400},
                                                                     {"unknown_op", 400},
                                                                     {"bad_argument", 400},
                                                                     {"unsupported_version", 400},
                                                                     {"bad_request", 400},
                                                                     {"unknown_control_point", 400},
                                                                     {"unknown_mesh", 404},
                                                                     {"not_found", 404},
                                                                     {"nothing_to_undo", 409},
                                                                     {"nothing_to_redo", 409},
                                                                     {"not_ready", 409},
                                                                     {"mesh_exists", 409},
                                                                     {"bad_mesh", 422},
                                                                     {"bad_format", 415},
                                                                     {"too_large", 413},
                                                                     {"too_many_meshes", 503},
                                                                     {"too_many_connections", 503},
                                                                     {"busy", 503},
                                                                     {"storage_failed", 503},
                                                                     {"mesh_moved", 503},
                                                                     {"method_not_allowed", 405},
                                                                     {"unauthorized", 401},
                                                                     {"forbidden", 403},
                                                                     {"internal", 500}};
  const auto it = statuses.find(code);
  return it == statuses.end() ? 400 : it->second;
}

HttpResponse error_response(const protocol::Error& error, unsigned version) {
  return json_response(http_status_of(error.code), protocol::error_json(error, nullptr), version);
}

std::optional<std::string> percent_decode(std::string_view text, bool plus_is_space) {
  std::string out;
  out.reserve(text.size());
  auto hex = [](char c) -> int {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
  };
  for (std::size_t i = 0; i < text.size(); ++i) {
    if (text[i] == '%') {
      if (i + 2 >= text.size()) return std::nullopt;
      const int hi = hex(text[i + 1]), lo = hex(text[i + 2]);
      if (hi < 0 || lo < 0) return std::nullopt;
      out += static_cast<char>(hi * 16 + lo);
      i += 2;
    } else if (plus_is_space && text[i] == '+') {
      out += ' ';
    } else {
      out += text[i];
    }
  }
  return out;
}

std::optional<std::vector<std::pair<std::string, std::string>>> parse_query(
    std::string_view query) {
  std::vector<std::pair<std::string, std::string>> out;
  while (!query.empty()) {
    const std::size_t amp = query.find('&');
    const std::string_view part = query.substr(0, amp);
    query = amp == std::string_view::npos ? std::string_view() : query.substr(amp + 1);
    if (part.empty()) continue;
    const std::size_t eq = part.find('=');
    auto name = percent_decode(part.substr(0, eq), true);
    auto value = percent_decode(eq == std::string_view::npos ? "" : part.substr(eq + 1), true);
    if (!name || !value || name->empty()) return std::nullopt;
    out.emplace_back(std::move(*name), std::move(*value));
  }
  return out;
}

std::optional<std::string_view> header_token(const HttpRequest& req) {
  const auto authorization = req.find(http::field::authorization);
  if (authorization == req.end()) return std::nullopt;
  // Present but not Bearer: not a valid token (401, not "no token").
  return bearer_token(authorization->value()).value_or(std::string_view());
}

AccessResult check_access(ServerContext& context, const HttpRequest& req, Need need,
                          std::optional<std::string_view> token, bool check_origin) {
  const unsigned v = req.version();
  const auto refuse = [&](std::string_view code, std::string message) {
    return AccessResult{Role::none,
                        error_response(protocol::make_error(code, std::move(message)), v)};
  };
  const auto host_field = req.find(http::field::host);
  const std::string_view host = host_field == req.end() ? std::string_view() : host_field->value();
  if (host_field == req.end()) {
    if (v >= 11) return refuse(sc::bad_request, "HTTP/1.1 needs a Host header");
  } else if (!host_allowed(context.site, host)) {
    return refuse(ec::forbidden,
                  "Host \"" + protocol::shown(host) +
                      "\" is not a name of this server (--allow-host NAME adds one)");
  }
  if (check_origin) {
    const auto origin = req.find(http::field::origin);
    if (origin != req.end() && !origin_allowed(context.site, origin->value(), host)) {
      return refuse(ec::forbidden, "pages from origin \"" + protocol::shown(origin->value()) +
                                       "\" may not do this (--allow-origin ORIGIN allows one)");
    }
  }
  const Role role = context.tokens.role_of(token.value_or(""));
  if (need == Need::nothing) return {role, std::nullopt};
  if (role == Role::none) {
    AccessResult result = refuse(ec::unauthorized, token ? "the token is not valid"
                                                         : "this server needs a token: "
                                                           "Authorization: Bearer TOKEN");
    result.refusal->set(
        http::field::www_authenticate,
        token ? R"(Bearer realm="deformd", error="invalid_token")" : R"(Bearer realm="deformd")");
    return result;
  }
  if (need == Need::edit && role != Role::edit) {
    return refuse(ec::forbidden, "a read token cannot change anything");
  }
  return {role, std::nullopt};
}

namespace {

/// The methods the API has, for Allow and CORS preflights.
constexpr std::string_view api_methods = "GET, HEAD, POST, PUT, DELETE, OPTIONS";

/// OPTIONS: a CORS preflight (Origin and Access-Control-Request-Method) from an allowed origin
/// gets the CORS headers; from another origin, 403 and none; without Origin, 204 with Allow.
HttpResponse answer_options(ServerContext& context, const HttpRequest& req) {
  const unsigned v = req.version();
  const auto origin = req.find(http::field::origin);
  HttpResponse res{http::status::no_content, v};
  res.set(http::field::server, "deformd " DEFORMD_VERSION);
  if (origin == req.end()) {
    res.set(http::field::allow, api_methods);
    return res;
  }
  if (!origin_allowed(context.site, origin->value(), req[http::field::host])) {
    return error_response(protocol::make_error(ec::forbidden, "pages from origin \"" +
                                                                  protocol::shown(origin->value()) +
                                                                  "\" may not use this server"),
                          v);
  }
  res.set(http::field::access_control_allow_origin, origin->value());
  res.set(http::field::access_control_allow_methods, api_methods);
  res.set(http::field::access_control_allow_headers, "Authorization, Content-Type");
  res.set(http::field::access_control_max_age, "600");
  res.set(http::field::vary, "Origin");
  return res;
}

using Query = std::vector<std::pair<std::string, std::string>>;

/// What a route's handler is given: the request (its body may be moved from), its decoded query,
/// the `{id}` of a /api/meshes/{id} path (checked by protocol::is_valid_mesh_id; empty for other
/// routes), the caller's role and the one `respond` to call.
struct RouteCall {
  ServerContext& context;
  HttpRequest& req;
  const Query& query;
  std::string id;
  Role role;
  Respond respond;
  unsigned version() const { return req.version(); }
  void fail(std::string_view code, std::string message) {
    respond(error_response(protocol::make_error(code, std::move(message)), version()));
  }
};

using RouteHandler = void (*)(RouteCall&);

/// One method of a route; GET also answers HEAD (handle_http_request drops the body).
struct RouteMethod {
  http::verb verb;
  RouteHandler handler;
};

/// One path of the API (PROTOCOL.md 3). `path` is exact but for a `{id}` segment, which stands
/// for one mesh id. `any_method` routes answer every method with their first handler.
struct Route {
  std::string_view path;
  std::vector<RouteMethod> methods;
  bool any_method = false;
};

/// GET /api/access: the caller's role and whether the server needs tokens.
void answer_access(RouteCall& call) {
  call.respond(json_response(
      200,
      {{"role", role_name(call.role)}, {"auth", call.context.tokens.required() ? "token" : "none"}},
      call.version()));
}

/// GET /api/openapi.json.
void answer_openapi(RouteCall& call) {
  call.respond(text_response(200, std::string(openapi_json()), "application/json", call.version()));
}

/// GET /healthz: 503 while work on a compute thread runs past --command-time-budget.
void answer_health(RouteCall& call) {
  ServerContext& context = call.context;
  const auto stuck =
      context.watchdog.running_longer_than(context.options.command_time_budget_seconds);
  json health{{"status", stuck.empty() ? "ok" : "stuck"},
              {"meshes", context.registry.list().size()},
              {"connections", context.metrics.connections.load()},
              {"memory",
               {{"budget_bytes", context.memory.limit()}, {"used_bytes", context.memory.used()}}}};
  if (!stuck.empty()) {
    json list = json::array();
    for (const auto& work : stuck) list.push_back({{"work", work.what}, {"seconds", work.seconds}});
    health["stuck"] = std::move(list);
  }
  call.respond(json_response(stuck.empty() ? 200 : 503, health, call.version()));
}

/// The bytes each ready mesh holds, by part (MeshEntry::Memory), and its vertex count, so that
/// bytes per vertex can be read off.
std::string mesh_memory_metrics(const MeshRegistry& registry) {
  std::string bytes =
      "# HELP deformd_mesh_memory_bytes What a ready mesh holds, by part (docs/BENCHMARKS.md, "
      "Memory of a ready mesh).\n# TYPE deformd_mesh_memory_bytes gauge\n";
  std::string vertices =
      "# HELP deformd_mesh_vertices Vertices of a ready mesh.\n"
      "# TYPE deformd_mesh_vertices gauge\n";
  std::string commands =
      "# HELP deformd_mesh_commands_total Commands a held mesh applied here (since this "
      "instance began to serve it).\n# TYPE deformd_mesh_commands_total counter\n";
  for (const auto& entry : registry.list()) {
    commands += "deformd_mesh_commands_total{mesh=\"" + entry->id() + "\"} " +
                std::to_string(entry->commands_ok()) + "\n";
    const std::optional<MeshEntry::Memory> memory = entry->memory();
    if (!memory) continue;
    // Mesh ids are letters, digits, ., _ and - (is_valid_mesh_id): nothing to escape.
    const std::string mesh = "{mesh=\"" + entry->id() + "\"";
    const EditorMemory& e = memory->editor;
    for (const auto& [part, value] : {std::pair{"rest_mesh", e.rest_mesh},
                                      {"positions", e.positions},
                                      {"weights", e.weights},
                                      {"deformer", e.deformer},
                                      {"markers", e.markers},
                                      {"twist", e.twist},
                                      {"history", e.history},
                                      {"fixed", e.fixed},
                                      {"triangles_frame", memory->triangles_frame},
                                      {"positions_frame", memory->positions_frame},
                                      {"compact_base", memory->compact_base}}) {
      bytes += "deformd_mesh_memory_bytes" + mesh + ",part=\"" + part + "\"} " +
               std::to_string(value) + "\n";
    }
    bytes += "deformd_mesh_memory_bytes" + mesh + ",part=\"total\"} " +
             std::to_string(memory->total()) + "\n";
    vertices += "deformd_mesh_vertices" + mesh + "} " + std::to_string(memory->vertices) + "\n";
  }
  return bytes + vertices + commands;
}

/// GET /metrics: the counters of Metrics, then the memory budget, per-mesh memory, log syncs
/// and stuck work.
void answer_metrics(RouteCall& call) {
  ServerContext& context = call.context;
  std::string text = context.metrics.render(context.registry.count_by_state());
  if (context.shared_store) {
    text +=
        "# HELP deformd_instance_info This instance of a cluster (--instance-name).\n"
        "# TYPE deformd_instance_info gauge\ndeformd_instance_info{instance=\"" +
        context.instance_name + "\"} 1\n";
  }
  text +=
      "# HELP deformd_memory_budget_bytes --max-memory: what meshes, history and send "
      "queues may use.\n# TYPE deformd_memory_budget_bytes gauge\n";
  text += "deformd_memory_budget_bytes " + std::to_string(context.memory.limit()) + "\n";
  text +=
      "# HELP deformd_memory_budget_used_bytes Drawn from the memory budget, by use.\n"
      "# TYPE deformd_memory_budget_used_bytes gauge\n";
  for (const MemoryUse use : {MemoryUse::meshes, MemoryUse::history, MemoryUse::send_queues}) {
    text += std::string("deformd_memory_budget_used_bytes{use=\"") + memory_use_name(use) + "\"} " +
            std::to_string(context.memory.used(use)) + "\n";
  }
  text += mesh_memory_metrics(context.registry);
  text +=
      "# HELP deformd_log_syncs_total Group commits of the command logs (one per mesh log "
      "each).\n# TYPE deformd_log_syncs_total counter\n";
  text += "deformd_log_syncs_total " + std::to_string(context.journal.syncs()) + "\n";
  text +=
      "# HELP deformd_stuck_work Work running past --command-time-budget.\n"
      "# TYPE deformd_stuck_work gauge\n";
  text += "deformd_stuck_work " +
          std::to_string(
              context.watchdog.running_longer_than(context.options.command_time_budget_seconds)
                  .size()) +
          "\n";
  call.respond(text_response(200, std::move(text), "text/plain; version=0.0.4", call.version()));
}

/// /ws without an upgrade, any method: 426.
void answer_ws_without_upgrade(RouteCall& call) {
  HttpResponse res = error_response(
      protocol::make_error(sc::bad_request, "/ws takes a WebSocket upgrade"), call.version());
  res.result(http::status::upgrade_required);
  res.set(http::field::upgrade, "websocket");
  call.respond(std::move(res));
}

/// GET /api/meshes: every mesh's summary.
void list_meshes(RouteCall& call) {
  json meshes;
  try {
    meshes = mesh_list_json(call.context);
  } catch (const std::exception& e) {
    return call.fail(storage_failed, std::string("the shared store failed: ") + e.what());
  }
  call.respond(json_response(200, {{"meshes", std::move(meshes)}}, call.version()));
}

/// POST /api/meshes: an upload under a new id.
void post_mesh(RouteCall& call) {
  upload(call.context, std::move(call.req), std::nullopt, call.query, std::move(call.respond));
}

/// PUT /api/meshes/{id}: an upload under the caller's id.
void put_mesh(RouteCall& call) {
  upload(call.context, std::move(call.req), call.id, call.query, std::move(call.respond));
}

/// DELETE /api/meshes/{id}: answered 204 once the mesh's files are gone.
void delete_mesh(RouteCall& call) {
  auto entry = call.context.registry.remove(call.id);
  if (!entry && call.context.shared_store) {
    // Not held here: removed from the store under its lease, without loading it.
    if (auto error = delete_stored_mesh(call.context, call.id)) {
      return call.respond(error_response(*error, call.version()));
    }
    log_line("mesh " + call.id + " deleted from the shared store");
    HttpResponse res{http::status::no_content, call.version()};
    res.set(http::field::server, "deformd " DEFORMD_VERSION);
    return call.respond(std::move(res));
  }
  if (!entry) return call.fail(ec::unknown_mesh, "no mesh " + call.id);
  entry->mark_deleted([id = call.id, v = call.version(),
                       respond = std::move(call.respond)](std::optional<protocol::Error> e) {
    if (e) return respond(error_response(*e, v));
    log_line("mesh " + id + " deleted");
    HttpResponse res{http::status::no_content, v};
    res.set(http::field::server, "deformd " DEFORMD_VERSION);
    respond(std::move(res));
  });
}

/// The mesh of a /api/meshes/{id} route (claimed from a shared store when not held:
/// cluster.hpp), or nullptr after answering the error.
std::shared_ptr<MeshEntry> find_route_mesh(RouteCall& call) {
  auto found = find_mesh(call.context, call.id);
  if (!found.ok()) {
    call.respond(error_response(found.error(), call.version()));
    return nullptr;
  }
  return std::move(found).value();
}

/// GET /api/meshes/{id}: the mesh's details.
void mesh_details(RouteCall& call) {
  const auto entry = find_route_mesh(call);
  if (!entry) return;
  entry->details([v = call.version(), respond = std::move(call.respond)](json details) {
    respond(json_response(200, details, v));
  });
}

/// GET /api/meshes/{id}/mesh: a download (export_mesh).
void download_mesh(RouteCall& call) {
  if (const auto entry = find_route_mesh(call))
    export_mesh(entry, call.query, call.req, std::move(call.respond));
}

/// GET /api/meshes/{id}/weights?point=K: control point K's column of W (MeshEntry::weights).
void download_weights(RouteCall& call) {
  const auto entry = find_route_mesh(call);
  if (!entry) return;
  std::optional<std::uint32_t> point;
  for (const auto& [key, value] : call.query) {
    if (key != "point") {
      return call.fail(ec::bad_argument, "unknown query parameter (only point)");
    }
    if (point) return call.fail(ec::bad_argument, "point: given twice");
    const auto read = protocol::read_count(value, 0, std::numeric_limits<std::uint32_t>::max());
    if (!read) {
      return call.fail(ec::bad_argument, "point: expected a decimal control point id below 2^32");
    }
    point = static_cast<std::uint32_t>(*read);
  }
  if (!point) return call.fail(ec::bad_argument, "point: missing (?point=K, a control point id)");
  entry->weights(*point, [v = call.version(),
                          respond = std::move(call.respond)](protocol::Result<std::string> bytes) {
    if (!bytes.ok()) return respond(error_response(bytes.error(), v));
    respond(text_response(200, std::move(bytes).value(), "application/octet-stream", v));
  });
}

/// POST /api/meshes/{id}/twist-region: the region the twist command in the body would twist now
/// (MeshEntry::twist_region), with the revision it was found at.
void twist_region(RouteCall& call) {
  const auto entry = find_route_mesh(call);
  if (!entry) return;
  const unsigned v = call.version();
  if (media_type(call.req[http::field::content_type]) != "application/json") {
    return call.respond(error_response(
        protocol::make_error(sc::bad_format, "a twist region needs Content-Type: application/json"),
        v));
  }
  protocol::CommandLimits limits;
  limits.max_text_bytes = call.context.options.max_message_bytes;
  auto parsed = protocol::parse_command(std::string_view(call.req.body()), limits);
  if (!parsed.ok()) return call.respond(error_response(parsed.error(), v));
  auto* twist = std::get_if<TwistCommand>(&parsed.value().command.body);
  if (!twist) {
    return call.fail(ec::bad_argument,
                     "op: a twist region needs a twist command (\"op\":\"twist\")");
  }
  entry->twist_region(std::move(*twist), [v, respond = std::move(call.respond)](
                                             protocol::Result<MeshEntry::Export> region) {
    if (!region.ok()) return respond(error_response(region.error(), v));
    HttpResponse res =
        text_response(200, std::move(region.value().bytes), "application/octet-stream", v);
    res.set("X-Deformd-Revision", std::to_string(region.value().revision));
    respond(std::move(res));
  });
}

/// GET /api/meshes/{id}/history: the edit log as JSON lines.
void download_history(RouteCall& call) {
  const auto entry = find_route_mesh(call);
  if (!entry) return;
  entry->history([id = call.id, v = call.version(),
                  respond = std::move(call.respond)](protocol::Result<std::string> text) {
    if (!text.ok()) return respond(error_response(text.error(), v));
    HttpResponse res = text_response(200, std::move(text).value(), "application/x-ndjson", v);
    res.set(http::field::content_disposition, "attachment; filename=\"" + id + "-edits.jsonl\"");
    respond(std::move(res));
  });
}

/// GET /api/meshes/{id}/entries: the undo and redo history's entries (MeshEntry::entries).
void history_entries(RouteCall& call) {
  const auto entry = find_route_mesh(call);
  if (!entry) return;
  entry->entries(
      [v = call.version(), respond = std::move(call.respond)](protocol::Result<json> body) {
        if (!body.ok()) return respond(error_response(body.error(), v));
        respond(json_response(200, std::move(body).value(), v));
      });
}

/// POST /api/meshes/{id}/commands.
void post_mesh_commands(RouteCall& call) {
  if (const auto entry = find_route_mesh(call))
    post_commands(call.context, entry, call.req, std::move(call.respond));
}

/// Every route of PROTOCOL.md 3 but the editor's static files (any other GET outside /api/).
const std::vector<Route>& routes() {
  using http::verb;
  static const std::vector<Route> table{
      {"/api/access", {{verb::get, &answer_access}}},
      {"/api/openapi.json", {{verb::get, &answer_openapi}}},
      {"/healthz", {{verb::get, &answer_health}}},
      {"/metrics", {{verb::get, &answer_metrics}}},
      {"/ws", {{verb::get, &answer_ws_without_upgrade}}, true},
      {"/api/meshes", {{verb::get, &list_meshes}, {verb::post, &post_mesh}}},
      {"/api/meshes/{id}",
       {{verb::get, &mesh_details}, {verb::put, &put_mesh}, {verb::delete_, &delete_mesh}}},
      {"/api/meshes/{id}/mesh", {{verb::get, &download_mesh}}},
      {"/api/meshes/{id}/weights", {{verb::get, &download_weights}}},
      {"/api/meshes/{id}/history", {{verb::get, &download_history}}},
      {"/api/meshes/{id}/entries", {{verb::get, &history_entries}}},
      {"/api/meshes/{id}/commands", {{verb::post, &post_mesh_commands}}},
      {"/api/meshes/{id}/twist-region", {{verb::post, &twist_region}}},
  };
  return table;
}

/// Whether `path` matches `pattern`, segment by segment; `{id}` matches any one segment (even an
/// empty one, which the id check then refuses) and is stored in `id`.
bool route_matches(std::string_view pattern, std::string_view path, std::string& id) {
  constexpr std::string_view id_segment = "/{id}";
  while (true) {
    const std::size_t p = pattern.find('/', 1), q = path.find('/', 1);
    const std::string_view want = pattern.substr(0, p), got = path.substr(0, q);
    if (want == id_segment) {
      if (got.empty() || got.front() != '/') return false;
      id = std::string(got.substr(1));
    } else if (want != got) {
      return false;
    }
    if (p == std::string_view::npos || q == std::string_view::npos) {
      return p == std::string_view::npos && q == std::string_view::npos;
    }
    pattern.remove_prefix(p);
    path.remove_prefix(q);
  }
}

/// The Allow header of a route: its methods in table order, HEAD after GET.
std::string allow_header(const Route& route) {
  std::string allow;
  for (const RouteMethod& m : route.methods) {
    if (!allow.empty()) allow += ", ";
    allow += m.verb == http::verb::get ? "GET, HEAD" : std::string(http::to_string(m.verb));
  }
  return allow;
}

/// Runs a route that goes to the shared store (about a mesh this instance does not hold: it
/// claims the mesh, or deletes it; or the mesh list) on the claims thread: the store's round
/// trips never hold up this I/O thread's other connections. The request and its query live
/// until the answer goes.
void route_on_claims_thread(RouteCall call, HttpRequest&& req, Query query, RouteHandler handler) {
  struct Held {
    HttpRequest req;
    Query query;
  };
  auto held = std::make_shared<Held>(Held{std::move(req), std::move(query)});
  Respond respond = [held, respond = std::move(call.respond)](HttpResponse r) {
    respond(std::move(r));
  };
  ServerContext& context = call.context;
  net::post(context.claims, [&context, held, id = std::move(call.id), role = call.role, handler,
                             respond = std::move(respond)]() mutable {
    const unsigned v = held->req.version();
    const Respond fallback = respond;  // answers once: ignored if the route answered
    try {
      RouteCall later{context, held->req, held->query, id, role, std::move(respond)};
      handler(later);
    } catch (...) {
      log_line("error: HTTP request about mesh " + id + " failed on the claims thread");
      fallback(error_response(
          protocol::make_error(ec::internal, "the request could not be handled"), v));
    }
  });
}

/// Routes one request, after the access rules: the table's route (404 for another /api/ path,
/// 400 for a bad mesh id, 405 with Allow for a method the route lacks), else a static file.
void route_http_request(ServerContext& context, HttpRequest&& req, Respond respond) {
  const unsigned v = req.version();
  const std::string_view target = req.target();
  const std::size_t question = target.find('?');
  const std::string path(target.substr(0, question));
  const auto query = parse_query(question == std::string_view::npos ? std::string_view()
                                                                    : target.substr(question + 1));
  if (!query) {
    return respond(
        error_response(protocol::make_error(sc::bad_request, "malformed query string"), v));
  }
  // HEAD is GET without the body (handle_http_request drops it).
  const http::verb method = req.method() == http::verb::head ? http::verb::get : req.method();
  const bool reading = method == http::verb::get || method == http::verb::options;
  AccessResult access =
      check_access(context, req, need_of(path, req.method()), header_token(req), !reading);
  if (access.refusal) return respond(std::move(*access.refusal));
  if (method == http::verb::options) return respond(answer_options(context, req));

  for (const Route& route : routes()) {
    std::string id;
    if (!route_matches(route.path, path, id)) continue;
    RouteCall call{context, req, *query, std::move(id), access.role, std::move(respond)};
    if (route.path.find("{id}") != std::string_view::npos && !protocol::is_valid_mesh_id(call.id)) {
      return call.fail(sc::bad_request, "mesh id: 1-64 of A-Z a-z 0-9 . _ - (not starting with .)");
    }
    const auto handler =
        std::find_if(route.methods.begin(), route.methods.end(),
                     [&](const RouteMethod& m) { return route.any_method || m.verb == method; });
    if (handler == route.methods.end()) {
      return call.respond(method_not_allowed(allow_header(route), v));
    }
    // A round trip to the shared store (a claim, a delete, the list) goes off this I/O thread.
    if ((!call.id.empty() && claims_from_store(context, call.id)) ||
        (context.shared_store && handler->handler == &list_meshes)) {
      return route_on_claims_thread(std::move(call), std::move(req), std::move(*query),
                                    handler->handler);
    }
    return handler->handler(call);
  }
  if (path.substr(0, 5) == "/api/" || path == "/api") {
    return respond(error_response(protocol::make_error(sc::not_found, "no such path"), v));
  }
  if (method != http::verb::get) return respond(method_not_allowed("GET, HEAD", v));
  serve_static(context, req, path, respond);
}

}  // namespace

namespace {

/// `respond` wrapped with what every answer gets: called at most once (later calls are
/// ignored); X-Request-Id `request_id`; the log line of an /api/ request ("http METHOD PATH
/// STATUS MS ms request ID"); CORS headers for a listed --allow-origin page (a page of the
/// server's own origin needs none; others get none); no body for HEAD (its length stays).
Respond answer_once(ServerContext& context, const HttpRequest& req, std::string request_id,
                    std::shared_ptr<std::atomic<bool>> responded, Respond respond) {
  const bool head = req.method() == http::verb::head;
  std::string cors_origin;
  if (const auto origin = req.find(http::field::origin);
      origin != req.end() && origin_listed(context.site, origin->value())) {
    cors_origin = std::string(origin->value());
  }
  const std::string_view target = req.target();
  const std::string path(target.substr(0, target.find('?')));
  std::string log_head;
  if (path.substr(0, 5) == "/api/" || path == "/api") {
    log_head = "http " + std::string(req.method_string()) + " " + protocol::shown(path);
  }
  // In a cluster every answer names the instance that gave it.
  std::string instance = context.shared_store ? context.instance_name : std::string();
  return [responded = std::move(responded), head, cors_origin = std::move(cors_origin),
          request_id = std::move(request_id), log_head = std::move(log_head),
          instance = std::move(instance), started = std::chrono::steady_clock::now(),
          respond = std::move(respond)](HttpResponse response) {
    if (responded->exchange(true)) return;
    response.set("X-Request-Id", request_id);
    if (!instance.empty()) response.set("X-Deformd-Instance", instance);
    if (!log_head.empty()) {
      char ms[32];
      std::snprintf(
          ms, sizeof ms, "%.1f",
          std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - started)
              .count());
      log_line(log_head + " " + std::to_string(response.result_int()) + " " + ms + " ms request " +
               request_id);
    }
    if (!cors_origin.empty() &&
        response.find(http::field::access_control_allow_origin) == response.end()) {
      response.set(http::field::access_control_allow_origin, cors_origin);
      response.set(http::field::access_control_expose_headers,
                   "Location, WWW-Authenticate, ETag, Content-Disposition, X-Deformd-Revision, "
                   "X-Request-Id, X-Deformd-Instance");
      const std::string vary(response[http::field::vary]);
      response.set(http::field::vary, vary.empty() ? std::string("Origin") : vary + ", Origin");
    }
    if (head) {
      const std::size_t length = response.body().size();
      std::string().swap(response.body());
      if (response.result() != http::status::no_content) response.content_length(length);
    }
    respond(std::move(response));
  };
}

}  // namespace

void handle_http_request(ServerContext& context, HttpRequest&& req, Respond respond) {
  // The request id: echoed on the answer and in the log line of an API request.
  const std::string request_id = request_id_for(req["X-Request-Id"]);
  // `respond` is called exactly once: by the route, or here when the route throws before it.
  auto responded = std::make_shared<std::atomic<bool>>(false);
  Respond once = answer_once(context, req, request_id, responded, std::move(respond));
  const unsigned v = req.version();
  try {
    route_http_request(context, std::move(req), once);
  } catch (const std::exception& e) {
    log_line("error: HTTP request " + request_id + " failed: " + e.what());
    if (!responded->load()) {
      once(error_response(protocol::make_error(ec::internal, "the request could not be handled"),
                          v));
    }
  } catch (...) {
    log_line("error: HTTP request " + request_id + " failed");
    if (!responded->load()) {
      once(error_response(protocol::make_error(ec::internal, "the request could not be handled"),
                          v));
    }
  }
}

}  // namespace deformd::server
