#pragma once
// Who may do what (PROTOCOL.md 5, Security): tokens with roles, the route table saying what each
// request needs, and the Host and Origin rules. No I/O here but reading the token file.

#include <array>
#include <cstddef>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <boost/beast/http/verb.hpp>

namespace deformd::server {

/// What a token allows. Ordered: a role allows everything the ones before it allow.
enum class Role { none, read, edit };

/// "none", "read", "edit".
std::string_view role_name(Role role);

/// What a request needs: nothing (the editor's files, /healthz, preflights), a read token or an
/// edit token. When no token is configured, every request has the edit role.
enum class Need { nothing, read, edit };

/// The route table (PROTOCOL.md 5 lists it; tests/server/access_test.cpp checks the two agree):
/// - nothing: GET/HEAD /healthz, OPTIONS anything, GET/HEAD of any path outside /api, /metrics
///   and /ws (the editor's static files);
/// - read: GET/HEAD under /api and /metrics, and the WebSocket /ws (its commands need edit);
/// - edit: every other method under /api (POST, PUT, DELETE, and unknown ones, which are then
///   answered 405), and other methods outside /api (answered 405).
/// path: the request target's path, without the query.
Need need_of(std::string_view path, boost::beast::http::verb method);

/// Shortest and longest token, and its characters: A-Z a-z 0-9 - . _ ~ + (they fit in a
/// Sec-WebSocket-Protocol entry and a URL fragment unescaped).
inline constexpr std::size_t min_token_length = 16;
inline constexpr std::size_t max_token_length = 512;

/// Why `token` is not a valid token (without repeating it), or nullopt.
std::optional<std::string> token_problem(std::string_view token);

/// The configured tokens, kept as SHA-256 digests. role_of() compares a presented token with
/// every configured one in constant time (CRYPTO_memcmp on digests, no early exit), so the time
/// it takes says nothing about the tokens.
class TokenSet {
 public:
  /// Adds a token. Throws std::invalid_argument (naming `source`, never the token) when the
  /// token is not valid.
  void add(Role role, std::string_view token, const std::string& source);
  /// Adds the tokens of a token file's text: lines "edit TOKEN" or "read TOKEN"; blank lines and
  /// lines starting with '#' (after blanks) are skipped. Throws std::invalid_argument naming
  /// `source` and the line for any other line.
  void add_file_text(std::string_view text, const std::string& source);
  /// The role of `token`: the highest of the configured tokens equal to it, or none.
  Role role_of(std::string_view token) const;
  std::size_t size() const { return entries_.size(); }
  /// The first token added with `role` (for the editor URL printed at start-up), if any.
  const std::optional<std::string>& first(Role role) const;

 private:
  struct Entry {
    Role role;
    std::array<unsigned char, 32> digest;
  };
  std::vector<Entry> entries_;
  std::optional<std::string> first_edit_, first_read_;
};

/// Where the tokens come from (`deformd serve` options and environment).
struct TokenSources {
  std::string token_file;  ///< --token-file; empty: none
  std::string edit_token;  ///< DEFORMD_TOKEN; empty: none
  std::string read_token;  ///< DEFORMD_READ_TOKEN; empty: none
  /// True when any source is configured: then requests that need a role need a token, even
  /// when the token file lists none (an emptied file locks everyone out of the API).
  bool any() const { return !token_file.empty() || !edit_token.empty() || !read_token.empty(); }
};

/// Reads the tokens of `sources`. Throws std::runtime_error naming the file or variable that is
/// wrong (unreadable file, bad line, bad token), never a token.
TokenSet load_tokens(const TokenSources& sources);

/// The tokens in use, swapped whole on reload (thread-safe).
class Tokens {
 public:
  /// Loads `sources` (throws as load_tokens does).
  explicit Tokens(TokenSources sources);
  /// Re-reads the sources (SIGHUP). On an error the tokens in use stay, and the error's message
  /// is returned; nullopt on success.
  std::optional<std::string> reload();
  /// True when requests that need a role need a token.
  bool required() const { return sources_.any(); }
  /// The role of a presented token (edit for anyone when no token is required; none for an
  /// empty token when one is).
  Role role_of(std::string_view token) const;
  /// The tokens now in use.
  std::shared_ptr<const TokenSet> current() const;

 private:
  const TokenSources sources_;
  mutable std::mutex mutex_;
  std::shared_ptr<const TokenSet> set_;
};

/// The token of an `Authorization: Bearer TOKEN` header value (scheme case-insensitive), or
/// nullopt when the value is empty or another scheme.
std::optional<std::string_view> bearer_token(std::string_view authorization);

/// The subprotocol entry a WebSocket client offers to carry its token: "deformd.bearer.TOKEN".
inline constexpr std::string_view ws_token_prefix = "deformd.bearer.";
/// The subprotocol the server selects when the client offers it: "deformd".
inline constexpr std::string_view ws_subprotocol = "deformd";

/// What Sec-WebSocket-Protocol offered (comma-separated list).
struct OfferedSubprotocols {
  bool deformd = false;                ///< "deformd" is among them
  std::optional<std::string> token;    ///< from a "deformd.bearer.TOKEN" entry
};
OfferedSubprotocols parse_subprotocols(std::string_view header);

/// The Host and Origin rules.
struct SitePolicy {
  std::string bind_address;               ///< --host, as given (an IP address)
  std::vector<std::string> allowed_hosts;   ///< --allow-host (lower case; "*": any)
  std::vector<std::string> allowed_origins; ///< --allow-origin (lower case, no trailing '/')
  bool tls = false;                       ///< the server's own origin is https://HOST
};

/// True when `host` (a Host header value: NAME[:PORT], IPV4[:PORT] or [IPV6][:PORT]) names this
/// server: "localhost", an --allow-host name, the bind address, or, when the server binds to a
/// wildcard address (0.0.0.0, ::), any IP address. Names other than these are refused: a page
/// whose name an attacker points at 127.0.0.1 (DNS rebinding) sends its own name as Host.
bool host_allowed(const SitePolicy& policy, std::string_view host);

/// True when `origin` (an Origin header value) is the server's own (http[s]://HOST, HOST the
/// request's Host header) or an --allow-origin one. "null" never is.
bool origin_allowed(const SitePolicy& policy, std::string_view origin, std::string_view host);

/// True when `origin` is an --allow-origin one (cross-origin requests from it get CORS headers).
bool origin_listed(const SitePolicy& policy, std::string_view origin);

/// Why the server must not listen on `host` as configured, or nullopt: an address beyond
/// loopback needs a token unless `insecure_no_auth` (as Redis's protected mode). The message
/// says how to set one. A host that is not an IP address gives nullopt (binding reports it).
std::optional<std::string> exposure_refusal(std::string_view host, bool tokens_required,
                                            bool insecure_no_auth);

/// Normalises an --allow-origin value: "scheme://host[:port]" in lower case without a trailing
/// '/'. Throws std::invalid_argument for anything else (paths, "null", "*").
std::string normalize_origin(std::string_view origin);

}  // namespace deformd::server
