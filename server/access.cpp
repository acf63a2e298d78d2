#include "server/access.hpp"

#include <openssl/crypto.h>
#include <openssl/evp.h>

#include <algorithm>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include <boost/asio/ip/address.hpp>

#include "server/http_text.hpp"

namespace deformd::server {
namespace {

namespace http = boost::beast::http;

std::array<unsigned char, 32> sha256(std::string_view bytes) {
  std::array<unsigned char, 32> digest{};
  unsigned int length = 0;
  if (EVP_Digest(bytes.data(), bytes.size(), digest.data(), &length, EVP_sha256(), nullptr) != 1 ||
      length != digest.size()) {
    throw std::runtime_error("SHA-256 failed");
  }
  return digest;
}

bool starts_with(std::string_view text, std::string_view prefix) {
  return text.substr(0, prefix.size()) == prefix;
}

/// The host part of a Host header value, lower case, without port and brackets; nullopt when
/// malformed.
std::optional<std::string> host_name(std::string_view host) {
  if (host.empty()) return std::nullopt;
  if (host.front() == '[') {
    const std::size_t close = host.find(']');
    if (close == std::string_view::npos) return std::nullopt;
    const std::string_view rest = host.substr(close + 1);
    if (!rest.empty() && rest.front() != ':') return std::nullopt;
    return lower_ascii(host.substr(1, close - 1));
  }
  const std::size_t colon = host.find(':');
  if (colon != std::string_view::npos && host.find(':', colon + 1) != std::string_view::npos) {
    return std::nullopt;  // an IPv6 address must be in brackets
  }
  return lower_ascii(host.substr(0, colon));
}

}  // namespace

std::string_view role_name(Role role) {
  switch (role) {
    case Role::none:
      return "none";
    case Role::read:
      return "read";
    case Role::edit:
      return "edit";
  }
  return "none";
}

Need need_of(std::string_view path, http::verb method) {
  const bool reading = method == http::verb::get || method == http::verb::head;
  if (method == http::verb::options) return Need::nothing;
  const bool api = path == "/api" || starts_with(path, "/api/");
  if (api || path == "/metrics" || path == "/ws") return reading ? Need::read : Need::edit;
  return reading ? Need::nothing : Need::edit;  // /healthz and the editor's files
}

std::optional<std::string> token_problem(std::string_view token) {
  if (token.size() < min_token_length || token.size() > max_token_length) {
    return "a token has " + std::to_string(min_token_length) + " to " +
           std::to_string(max_token_length) + " characters (this one has " +
           std::to_string(token.size()) + "); make one with: openssl rand -hex 32";
  }
  for (const char c : token) {
    const bool ok = (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') ||
                    c == '-' || c == '.' || c == '_' || c == '~' || c == '+';
    if (!ok) return std::string("a token has only the characters A-Z a-z 0-9 - . _ ~ +");
  }
  return std::nullopt;
}

void TokenSet::add(Role role, std::string_view token, const std::string& source) {
  if (role == Role::none) throw std::invalid_argument(source + ": a token needs a role");
  if (auto problem = token_problem(token)) throw std::invalid_argument(source + ": " + *problem);
  entries_.push_back({role, sha256(token)});
  auto& first = role == Role::edit ? first_edit_ : first_read_;
  if (!first) first = std::string(token);
}

void TokenSet::add_file_text(std::string_view text, const std::string& source) {
  std::size_t line_number = 0;
  while (!text.empty() || line_number == 0) {
    ++line_number;
    const std::size_t end = std::min(text.find('\n'), text.size());
    const std::string_view line = trim_blanks(text.substr(0, end));
    text.remove_prefix(std::min(end + 1, text.size()));
    if (line.empty() || line.front() == '#') {
      if (text.empty()) break;
      continue;
    }
    const std::size_t blank = line.find_first_of(" \t");
    const std::string_view kind = line.substr(0, blank);
    const std::string_view token =
        blank == std::string_view::npos ? std::string_view() : trim_blanks(line.substr(blank));
    const std::string where = source + " line " + std::to_string(line_number);
    if (kind != "edit" && kind != "read") {
      throw std::invalid_argument(where + ": expected \"edit TOKEN\" or \"read TOKEN\"");
    }
    if (token.empty() || token.find_first_of(" \t") != std::string_view::npos) {
      throw std::invalid_argument(where + ": expected one token after \"" + std::string(kind) +
                                  "\"");
    }
    add(kind == "edit" ? Role::edit : Role::read, token, where);
  }
}

Role TokenSet::role_of(std::string_view token) const {
  const auto digest = sha256(token);
  int best = 0;
  for (const Entry& entry : entries_) {
    // Every entry is compared, whatever matched before: no early exit.
    const int equal = CRYPTO_memcmp(entry.digest.data(), digest.data(), digest.size()) == 0;
    const int role = static_cast<int>(entry.role);
    best = std::max(best, equal * role);
  }
  return static_cast<Role>(best);
}

const std::optional<std::string>& TokenSet::first(Role role) const {
  static const std::optional<std::string> none;
  if (role == Role::edit) return first_edit_;
  if (role == Role::read) return first_read_;
  return none;
}

TokenSet load_tokens(const TokenSources& sources) {
  TokenSet set;
  try {
    if (!sources.edit_token.empty()) set.add(Role::edit, sources.edit_token, "DEFORMD_TOKEN");
    if (!sources.read_token.empty()) set.add(Role::read, sources.read_token, "DEFORMD_READ_TOKEN");
    if (!sources.token_file.empty()) {
      std::ifstream in(sources.token_file, std::ios::binary);
      if (!in) throw std::invalid_argument("--token-file " + sources.token_file + ": cannot read it");
      std::ostringstream text;
      text << in.rdbuf();
      if (in.bad()) throw std::invalid_argument("--token-file " + sources.token_file + ": read failed");
      set.add_file_text(text.str(), "--token-file " + sources.token_file);
    }
  } catch (const std::invalid_argument& e) {
    throw std::runtime_error(e.what());
  }
  return set;
}

Tokens::Tokens(TokenSources sources)
    : sources_(std::move(sources)), set_(std::make_shared<TokenSet>(load_tokens(sources_))) {}

std::optional<std::string> Tokens::reload() {
  try {
    auto fresh = std::make_shared<const TokenSet>(load_tokens(sources_));
    std::lock_guard lock(mutex_);
    set_ = std::move(fresh);
    return std::nullopt;
  } catch (const std::exception& e) {
    return std::string(e.what());
  }
}

Role Tokens::role_of(std::string_view token) const {
  if (!required()) return Role::edit;
  if (token.empty()) return Role::none;
  return current()->role_of(token);
}

std::shared_ptr<const TokenSet> Tokens::current() const {
  std::lock_guard lock(mutex_);
  return set_;
}

std::optional<std::string_view> bearer_token(std::string_view authorization) {
  authorization = trim_blanks(authorization);
  constexpr std::string_view scheme = "bearer ";
  if (authorization.size() <= scheme.size() ||
      lower_ascii(authorization.substr(0, scheme.size())) != scheme) {
    return std::nullopt;
  }
  const std::string_view token = trim_blanks(authorization.substr(scheme.size()));
  if (token.empty()) return std::nullopt;
  return token;
}

OfferedSubprotocols parse_subprotocols(std::string_view header) {
  OfferedSubprotocols offered;
  while (!header.empty()) {
    const std::size_t comma = std::min(header.find(','), header.size());
    const std::string_view entry = trim_blanks(header.substr(0, comma));
    header.remove_prefix(std::min(comma + 1, header.size()));
    if (entry == ws_subprotocol) {
      offered.deformd = true;
    } else if (starts_with(entry, ws_token_prefix) && !offered.token) {
      offered.token = std::string(entry.substr(ws_token_prefix.size()));
    }
  }
  return offered;
}

bool host_allowed(const SitePolicy& policy, std::string_view host) {
  const auto name = host_name(trim_blanks(host));
  if (!name || name->empty()) return false;
  if (*name == "localhost") return true;
  for (const std::string& allowed : policy.allowed_hosts) {
    if (allowed == "*" || allowed == *name) return true;
  }
  boost::system::error_code ec;
  const auto address = boost::asio::ip::make_address(*name, ec);
  if (ec) return false;  // a name that is not listed
  const auto bound = boost::asio::ip::make_address(policy.bind_address, ec);
  if (ec) return false;
  if (bound.is_unspecified()) return true;  // 0.0.0.0 or ::: any address of the machine
  return address == bound;
}

bool origin_listed(const SitePolicy& policy, std::string_view origin) {
  const std::string normalized = lower_ascii(trim_blanks(origin));
  return std::find(policy.allowed_origins.begin(), policy.allowed_origins.end(), normalized) !=
         policy.allowed_origins.end();
}

bool origin_allowed(const SitePolicy& policy, std::string_view origin, std::string_view host) {
  const std::string normalized = lower_ascii(trim_blanks(origin));
  if (normalized.empty() || normalized == "null") return false;
  const std::string own = (policy.tls ? "https://" : "http://") + lower_ascii(trim_blanks(host));
  return normalized == own || origin_listed(policy, normalized);
}

std::optional<std::string> exposure_refusal(std::string_view host, bool tokens_required,
                                            bool insecure_no_auth) {
  boost::system::error_code ec;
  const auto address = boost::asio::ip::make_address(std::string(host), ec);
  if (ec || address.is_loopback() || tokens_required || insecure_no_auth) return std::nullopt;
  return "refusing to listen on " + std::string(host) +
         " without a token: anyone who can reach it could read, change and delete every mesh.\n"
         "Set one: DEFORMD_TOKEN=$(openssl rand -hex 32) deformd serve ... (or --token-file FILE "
         "with lines \"edit TOKEN\"), or bind to 127.0.0.1, or pass --insecure-no-auth if a "
         "proxy in front checks who may connect";
}

std::string normalize_origin(std::string_view origin) {
  std::string value = lower_ascii(trim_blanks(origin));
  while (!value.empty() && value.back() == '/') value.pop_back();
  const std::size_t scheme_end = value.find("://");
  const bool scheme_ok = scheme_end != std::string::npos &&
                         (value.substr(0, scheme_end) == "http" ||
                          value.substr(0, scheme_end) == "https");
  const std::string rest = scheme_ok ? value.substr(scheme_end + 3) : std::string();
  if (!scheme_ok || rest.empty() || rest.find_first_of("/?#@ ") != std::string::npos) {
    throw std::invalid_argument("--allow-origin: expected http[s]://HOST[:PORT], got \"" +
                                std::string(origin) + "\"");
  }
  return value;
}

}  // namespace deformd::server
