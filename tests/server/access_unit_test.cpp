// The access rules without a server (server/access.hpp): token files, constant-time roles,
// bearer headers, subprotocol lists, Host and Origin rules, the exposure check, and the route
// table against the one PROTOCOL.md shows.

#include <gtest/gtest.h>

#include <fstream>
#include <regex>
#include <sstream>

#include "server/access.hpp"

namespace deformd::server {
namespace {

namespace http = boost::beast::http;

const std::string edit_token = "edit-token-0123456789abcdef";
const std::string read_token = "read-token-0123456789abcdef";

TEST(TokenSet, FileLinesCommentsAndRoles) {
  TokenSet set;
  set.add_file_text("# a comment\n\n   # indented comment\nedit " + edit_token +
                        "\r\n\tread   " + read_token + "  \nread " + edit_token + "\n",
                    "tokens");
  EXPECT_EQ(set.size(), 3u);
  EXPECT_EQ(set.role_of(edit_token), Role::edit);  // the highest of its entries
  EXPECT_EQ(set.role_of(read_token), Role::read);
  EXPECT_EQ(set.role_of(""), Role::none);
  EXPECT_EQ(set.role_of(edit_token.substr(0, edit_token.size() - 1)), Role::none);
  EXPECT_EQ(set.role_of(edit_token + "x"), Role::none);
  EXPECT_EQ(set.first(Role::edit), edit_token);
  EXPECT_EQ(set.first(Role::read), read_token);
  TokenSet empty;
  empty.add_file_text("", "tokens");
  EXPECT_EQ(empty.size(), 0u);
  EXPECT_EQ(empty.role_of(edit_token), Role::none);
}

TEST(TokenSet, BadLinesAreNamedWithoutTheToken) {
  const std::vector<std::pair<std::string, std::string>> cases{
      {"admin " + edit_token, "line 1"},
      {"# ok\nedit", "line 2"},
      {"edit " + edit_token + " extra", "line 1"},
      {"\n\nread short", "line 3"},
      {"edit " + edit_token + "!", "line 1"},
      {"edit " + std::string(600, 'a'), "line 1"},
      {edit_token, "line 1"}};
  for (const auto& [text, where] : cases) {
    SCOPED_TRACE(text);
    TokenSet set;
    try {
      set.add_file_text(text, "tokens");
      ADD_FAILURE() << "accepted";
    } catch (const std::invalid_argument& e) {
      const std::string message = e.what();
      EXPECT_NE(message.find("tokens " + where), std::string::npos) << message;
      EXPECT_EQ(message.find(edit_token), std::string::npos) << message;
      EXPECT_EQ(message.find("short"), std::string::npos) << message;
    }
  }
  EXPECT_FALSE(token_problem(std::string(16, 'a')).has_value());
  EXPECT_FALSE(token_problem("A-Z.a_z~0+9-abcdefgh").has_value());
  EXPECT_TRUE(token_problem(std::string(15, 'a')).has_value());
  EXPECT_TRUE(token_problem(std::string(513, 'a')).has_value());
  EXPECT_TRUE(token_problem("abcdefghijklmnop=").has_value());
  EXPECT_TRUE(token_problem("abcdefghijklmnop/").has_value());
}

TEST(Tokens, SourcesAndReload) {
  const std::string path = ::testing::TempDir() + "/deformd-access-unit-tokens";
  std::ofstream(path) << "edit " << edit_token << "\n";
  Tokens tokens({path, "", read_token});
  EXPECT_TRUE(tokens.required());
  EXPECT_EQ(tokens.role_of(edit_token), Role::edit);
  EXPECT_EQ(tokens.role_of(read_token), Role::read);
  EXPECT_EQ(tokens.role_of(""), Role::none);
  std::ofstream(path) << "read " << edit_token << "\n";
  EXPECT_FALSE(tokens.reload().has_value());
  EXPECT_EQ(tokens.role_of(edit_token), Role::read);
  std::ofstream(path) << "bad line\n";
  EXPECT_TRUE(tokens.reload().has_value());
  EXPECT_EQ(tokens.role_of(edit_token), Role::read);  // the old set stays
  std::remove(path.c_str());
  EXPECT_TRUE(tokens.reload().has_value());  // unreadable: the old set stays
  EXPECT_EQ(tokens.role_of(edit_token), Role::read);

  Tokens open({"", "", ""});
  EXPECT_FALSE(open.required());
  EXPECT_EQ(open.role_of(""), Role::edit);
  EXPECT_THROW(Tokens({"", "short", ""}), std::runtime_error);
}

TEST(Access, BearerAndSubprotocols) {
  EXPECT_EQ(bearer_token("Bearer " + edit_token), edit_token);
  EXPECT_EQ(bearer_token("bearer   " + edit_token + " "), edit_token);
  EXPECT_FALSE(bearer_token("Basic " + edit_token).has_value());
  EXPECT_FALSE(bearer_token("Bearer ").has_value());
  EXPECT_FALSE(bearer_token("").has_value());
  EXPECT_FALSE(bearer_token(edit_token).has_value());

  const auto both = parse_subprotocols("deformd, deformd.bearer." + edit_token);
  EXPECT_TRUE(both.deformd);
  EXPECT_EQ(both.token, edit_token);
  const auto only_token = parse_subprotocols("deformd.bearer." + edit_token);
  EXPECT_FALSE(only_token.deformd);
  EXPECT_EQ(only_token.token, edit_token);
  const auto none = parse_subprotocols("chat,  superchat");
  EXPECT_FALSE(none.deformd);
  EXPECT_FALSE(none.token.has_value());
  EXPECT_FALSE(parse_subprotocols("").deformd);
}

TEST(Access, HostRule) {
  SitePolicy loopback{"127.0.0.1", {"deformd.internal"}, {}, false};
  for (const char* host : {"127.0.0.1", "127.0.0.1:8080", "localhost", "LOCALHOST:1",
                           "deformd.internal", "Deformd.Internal:443"}) {
    EXPECT_TRUE(host_allowed(loopback, host)) << host;
  }
  for (const char* host : {"", "evil.example", "evil.example:80", "127.0.0.2", "[::1]",
                           "localhost.evil.example", "deformd.internal.evil.example", "::1",
                           "[::1", "127.0.0.1:80:80", "[::1]x"}) {
    EXPECT_FALSE(host_allowed(loopback, host)) << host;
  }
  SitePolicy v6{"::1", {}, {}, false};
  EXPECT_TRUE(host_allowed(v6, "[::1]:8080"));
  EXPECT_FALSE(host_allowed(v6, "127.0.0.1"));
  SitePolicy wildcard{"0.0.0.0", {}, {}, false};
  EXPECT_TRUE(host_allowed(wildcard, "192.0.2.7:8080"));
  EXPECT_TRUE(host_allowed(wildcard, "[2001:db8::1]"));
  EXPECT_FALSE(host_allowed(wildcard, "deformd.example"));
  SitePolicy any{"127.0.0.1", {"*"}, {}, false};
  EXPECT_TRUE(host_allowed(any, "deformd.example"));
}

TEST(Access, OriginRule) {
  SitePolicy site{"127.0.0.1", {}, {normalize_origin("https://Editor.example/")}, false};
  EXPECT_TRUE(origin_allowed(site, "http://127.0.0.1:8080", "127.0.0.1:8080"));
  EXPECT_TRUE(origin_allowed(site, "HTTP://LOCALHOST:8080", "localhost:8080"));
  EXPECT_FALSE(origin_allowed(site, "http://127.0.0.1:8081", "127.0.0.1:8080"));
  EXPECT_FALSE(origin_allowed(site, "https://127.0.0.1:8080", "127.0.0.1:8080"));
  EXPECT_FALSE(origin_allowed(site, "null", "127.0.0.1:8080"));
  EXPECT_FALSE(origin_allowed(site, "", "127.0.0.1:8080"));
  EXPECT_TRUE(origin_allowed(site, "https://editor.example", "127.0.0.1:8080"));
  EXPECT_FALSE(origin_allowed(site, "https://editor.example.evil", "127.0.0.1:8080"));
  EXPECT_TRUE(origin_listed(site, "https://editor.example"));
  EXPECT_FALSE(origin_listed(site, "http://127.0.0.1:8080"));
  SitePolicy tls{"127.0.0.1", {}, {}, true};
  EXPECT_TRUE(origin_allowed(tls, "https://127.0.0.1:8443", "127.0.0.1:8443"));
  EXPECT_FALSE(origin_allowed(tls, "http://127.0.0.1:8443", "127.0.0.1:8443"));
  for (const char* bad : {"null", "*", "editor.example", "ftp://editor.example",
                          "https://editor.example/path", "https://", "https://a b"}) {
    EXPECT_THROW(normalize_origin(bad), std::invalid_argument) << bad;
  }
}

TEST(Access, ExposureRefusal) {
  EXPECT_TRUE(exposure_refusal("0.0.0.0", false, false).has_value());
  EXPECT_TRUE(exposure_refusal("::", false, false).has_value());
  EXPECT_TRUE(exposure_refusal("192.0.2.1", false, false).has_value());
  EXPECT_FALSE(exposure_refusal("0.0.0.0", true, false).has_value());
  EXPECT_FALSE(exposure_refusal("0.0.0.0", false, true).has_value());
  EXPECT_FALSE(exposure_refusal("127.0.0.1", false, false).has_value());
  EXPECT_FALSE(exposure_refusal("127.8.0.1", false, false).has_value());
  EXPECT_FALSE(exposure_refusal("::1", false, false).has_value());
  const std::string message = *exposure_refusal("0.0.0.0", false, false);
  EXPECT_NE(message.find("DEFORMD_TOKEN"), std::string::npos);
  EXPECT_NE(message.find("--token-file"), std::string::npos);
  EXPECT_NE(message.find("--insecure-no-auth"), std::string::npos);
}

std::optional<http::verb> verb_of(const std::string& name) {
  for (const http::verb v : {http::verb::get, http::verb::head, http::verb::post, http::verb::put,
                             http::verb::delete_, http::verb::options, http::verb::patch}) {
    if (std::string(http::to_string(v)) == name) return v;
  }
  return std::nullopt;
}

TEST(Access, RouteTableIsTheOnePROTOCOLShows) {
  const std::string path = std::string(DEFORMD_SOURCE_DIR) + "/protocol/PROTOCOL.md";
  std::ifstream in(path);
  ASSERT_TRUE(in) << path;
  std::stringstream text;
  text << in.rdbuf();
  const std::string doc = text.str();
  const std::size_t section = doc.find("## 5. Security");
  ASSERT_NE(section, std::string::npos);
  // Rows "| `METHOD PATH` ... | nothing|read|edit ...".
  const std::regex row(R"(\n\| `([A-Z]+) ([^`]+)`[^|]*\| (nothing|read|edit)\b)");
  std::size_t rows = 0;
  const std::string part = doc.substr(section);
  for (auto it = std::sregex_iterator(part.begin(), part.end(), row); it != std::sregex_iterator();
       ++it) {
    const std::string method = (*it)[1], shown = (*it)[3];
    std::string path = (*it)[2];
    path = std::regex_replace(path, std::regex(R"(\{id\})"), "pillar");
    path = path.substr(0, path.find('?'));
    SCOPED_TRACE(method + " " + path);
    const auto verb = verb_of(method);
    ASSERT_TRUE(verb.has_value());
    const Need need = need_of(path, *verb);
    const std::string name = need == Need::nothing ? "nothing" : need == Need::read ? "read" : "edit";
    EXPECT_EQ(name, shown);
    ++rows;
  }
  EXPECT_GE(rows, 14u);
}

}  // namespace
}  // namespace deformd::server
