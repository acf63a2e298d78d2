// libFuzzer target: one HTTP request, parsed from the input by Beast's request parser (with the
// server's header limit and a small body limit), answered by server::handle_http_request on a
// server context built once per process with one small mesh ("pillar"). The answer must come
// within a few seconds, exactly once, with a status >= 200; a JSON body must parse, and an error
// body must be {"error":{"code":string,"message":string}}; a HEAD answer has no body but its
// Content-Length. After each request the meshes are put back as they were (restore_meshes), so
// that every input runs against the same state.

#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <thread>
#include <utility>

#include <boost/asio/buffer.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket/rfc6455.hpp>
#include <nlohmann/json.hpp>

#include "core/generate.hpp"
#include "server/context.hpp"
#include "server/http_api.hpp"
#include "server/mesh_registry.hpp"

namespace {

namespace http = boost::beast::http;
using deformd::server::HttpRequest;
using deformd::server::HttpResponse;
using deformd::server::ServerContext;
using nlohmann::json;

constexpr std::size_t max_header_bytes = 16 * 1024;  // as the server's HTTP session
constexpr auto response_wait = std::chrono::seconds(5);
constexpr auto ready_wait = std::chrono::seconds(20);

[[noreturn]] void fail(const std::string& what) {
  std::fprintf(stderr, "http_fuzzer: %s\n", what.c_str());
  std::abort();
}

deformd::server::ServerOptions fuzz_options() {
  deformd::server::ServerOptions options;
  options.port = 0;
  options.io_threads = 1;
  options.compute_threads = 1;  // jobs run one at a time, in the order queued
  options.max_upload_bytes = 64 * 1024;
  options.max_vertices = 1000;
  options.max_meshes = 4;
  options.max_pending_commands = 64;
  // A small model on one thread: quick to precompute again.
  options.model.control_points.inner_count = 8;
  options.model.control_points.outer_count = 8;
  options.model.control_points.parallel = false;
  return options;
}

ServerContext& context() {
  static ServerContext* const c = new ServerContext(fuzz_options());  // lives until exit
  return *c;
}

/// The mesh every input starts with: "pillar", ready, at revision 0.
std::shared_ptr<deformd::server::MeshEntry>& pillar() {
  static auto* const entry = new std::shared_ptr<deformd::server::MeshEntry>;
  return *entry;
}

/// Waits until `entry` is no longer precomputing.
void wait_precomputed(const deformd::server::MeshEntry& entry) {
  const auto until = std::chrono::steady_clock::now() + ready_wait;
  while (entry.state() == deformd::server::MeshState::precomputing) {
    if (std::chrono::steady_clock::now() > until) fail("a mesh never finished precomputing");
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
}

/// Back to the state every input starts from: any other mesh is removed (once its precompute
/// is over, so that no work piles up on the compute thread), and the pillar is added anew when
/// it is gone or was edited.
void restore_meshes(ServerContext& c) {
  bool pillar_kept = false;
  for (const auto& entry : c.registry.list()) {
    if (entry == pillar() && entry->summary().at("revision") == 0) {
      pillar_kept = true;
      continue;
    }
    if (c.registry.remove(entry->id())) entry->mark_deleted();
    wait_precomputed(*entry);
  }
  if (pillar_kept) return;
  deformd::Mesh mesh = deformd::make_square_pillar({.across = 2, .along = 4});
  pillar() = std::make_shared<deformd::server::MeshEntry>(c, "pillar", "demo", 0,
                                                          mesh.vertex_count(), mesh.face_count());
  if (auto error = c.registry.insert(pillar())) fail("cannot add the mesh: " + error->message);
  pillar()->start_precompute(std::move(mesh), c.options.model, 0);
  wait_precomputed(*pillar());
  if (pillar()->state() != deformd::server::MeshState::ready) fail("the mesh failed to precompute");
}

/// holder["error"] is {"code": string, "message": string}.
void check_error_object(const json& holder, const std::string& where) {
  const auto it = holder.find("error");
  if (it == holder.end() || !it->is_object()) fail(where + ": no error object");
  const auto code = it->find("code");
  const auto message = it->find("message");
  if (code == it->end() || !code->is_string()) fail(where + ": error.code is not a string");
  if (message == it->end() || !message->is_string()) {
    fail(where + ": error.message is not a string");
  }
}

void check_response(const HttpResponse& res, bool head) {
  const unsigned status = res.result_int();
  if (status < 200 || status > 599) fail("status " + std::to_string(status));
  const std::string_view type = res[http::field::content_type];
  const bool is_json = type.substr(0, 16) == "application/json";
  if (status >= 400 && !is_json) fail("an error answer that is not JSON");
  if (head) {
    // HEAD: the GET's headers, its length included, and no body.
    if (!res.body().empty()) fail("a HEAD answer with a body");
    if (status != 204 && !res.has_content_length()) fail("a HEAD answer without Content-Length");
    return;
  }
  if (!is_json) return;
  json body;
  try {
    body = json::parse(res.body());
  } catch (const json::exception& e) {
    fail(std::string("a JSON body that does not parse: ") + e.what());
  }
  if (status >= 400) check_error_object(body, "error answer");
  if (body.is_object() && body.contains("error")) check_error_object(body, "answer");
  if (body.is_array()) {
    for (const json& element : body) {
      if (element.is_object() && element.contains("error")) check_error_object(element, "batch");
    }
  }
}

struct Answer {
  std::mutex mutex;
  std::condition_variable done;
  std::optional<HttpResponse> response;
  int calls = 0;
};

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  restore_meshes(context());
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  ServerContext& c = context();
  http::request_parser<http::string_body> parser;
  parser.header_limit(max_header_bytes);
  parser.body_limit(c.options.max_upload_bytes);
  parser.eager(true);
  boost::beast::error_code ec;
  std::size_t used = 0;
  while (used < size && !parser.is_done()) {
    const std::size_t n = parser.put(boost::asio::buffer(data + used, size - used), ec);
    if (ec == http::error::need_more) break;
    if (ec) return 0;
    if (n == 0) break;
    used += n;
  }
  if (!parser.is_done()) {
    ec = {};
    parser.put_eof(ec);
    if (ec || !parser.is_done()) return 0;
  }
  HttpRequest request = parser.release();
  const bool head = request.method() == http::verb::head;
  // The HTTP session hands upgrades to the WebSocket session, never to handle_http_request.
  if (boost::beast::websocket::is_upgrade(request)) return 0;

  auto answer = std::make_shared<Answer>();
  deformd::server::handle_http_request(c, std::move(request), [answer](HttpResponse res) {
    std::lock_guard lock(answer->mutex);
    if (++answer->calls > 1) fail("respond called twice for one request");
    answer->response = std::move(res);
    answer->done.notify_all();
  });
  {
    std::unique_lock lock(answer->mutex);
    if (!answer->done.wait_for(lock, response_wait, [&] { return answer->calls > 0; })) {
      fail("no answer within 5 seconds");
    }
    check_response(*answer->response, head);
  }
  restore_meshes(c);
  return 0;
}
