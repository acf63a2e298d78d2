// `deformd load`'s command line: defaults, bounds, the URL, loopback only unless allowed, the
// mesh list and uploads, the token.

#include <gtest/gtest.h>

#include <string>
#include <string_view>
#include <vector>

#include "app/subcommand.hpp"
#include "load/load_options.hpp"

namespace deformd::load {
namespace {

LoadOptions parse(std::vector<std::string_view> args, std::string_view env_token = "") {
  return parse_load_options(args, env_token);
}

/// The required options plus `more`.
std::vector<std::string_view> with(std::vector<std::string_view> more) {
  std::vector<std::string_view> args{"--url", "ws://127.0.0.1:8080", "--mesh", "bunny", "--clients",
                                     "4",     "--duration",          "3"};
  args.insert(args.end(), more.begin(), more.end());
  return args;
}

TEST(LoadOptions, DefaultsAreTheDocumentedOnes) {
  const LoadOptions o = parse(with({}));
  EXPECT_EQ(o.url.host, "127.0.0.1");
  EXPECT_EQ(o.url.port, 8080);
  EXPECT_EQ(o.url.ws_target, "/ws");
  EXPECT_EQ(o.url.api_prefix, "");
  EXPECT_EQ(o.meshes, std::vector<std::string>{"bunny"});
  EXPECT_EQ(o.clients, 4u);
  EXPECT_EQ(o.duration_seconds, 3.0);
  EXPECT_EQ(o.rate_hz, default_rate_hz);
  EXPECT_EQ(o.rate_hz, 60.0);
  EXPECT_EQ(o.mode, LoadMode::drag);
  EXPECT_EQ(o.watchers, 0u);
  EXPECT_FALSE(o.json);
  EXPECT_FALSE(o.allow_remote);
  EXPECT_FALSE(o.ack);
  EXPECT_TRUE(o.token.empty());
  EXPECT_TRUE(o.upload_file.empty());
}

TEST(LoadOptions, UsageShowsTheDefaultsAndBounds) {
  const std::string usage = load_usage();
  for (const char* text :
       {"default 60", "at most 1000", "at most 3600", "default drag", "(default 0)", "at most 1024",
        "1..64; default 1", "at most 10 s", "at most 600 s", "--allow-remote", "--token T",
        "DEFORMD_TOKEN", "latency_ms {p50, p90, p99, max}",
        "at most every\n                      20 ms"}) {
    EXPECT_NE(usage.find(text), std::string::npos) << text << "\n" << usage;
  }
}

TEST(LoadOptions, EveryOptionIsRead) {
  const LoadOptions o =
      parse(with({"--rate", "120.5", "--mode", "mixed", "--watchers", "2", "--json", "--token",
                  "abcdefghijklmnop0123", "--allow-remote", "--ack"}));
  EXPECT_EQ(o.rate_hz, 120.5);
  EXPECT_EQ(o.mode, LoadMode::mixed);
  EXPECT_EQ(o.watchers, 2u);
  EXPECT_TRUE(o.json);
  EXPECT_EQ(o.token, "abcdefghijklmnop0123");
  EXPECT_TRUE(o.allow_remote);
  EXPECT_TRUE(o.ack);
  EXPECT_EQ(parse(with({"--mode=twist"})).mode, LoadMode::twist);
}

TEST(LoadOptions, MissingRequiredOptionsAreUsageErrors) {
  EXPECT_THROW(parse({"--mesh", "bunny", "--clients", "1", "--duration", "1"}), app::UsageError);
  EXPECT_THROW(parse({"--url", "ws://127.0.0.1:1", "--clients", "1", "--duration", "1"}),
               app::UsageError);
  EXPECT_THROW(parse({"--url", "ws://127.0.0.1:1", "--mesh", "b", "--duration", "1"}),
               app::UsageError);
  EXPECT_THROW(parse({"--url", "ws://127.0.0.1:1", "--mesh", "b", "--clients", "1"}),
               app::UsageError);
  EXPECT_THROW(parse(with({"extra"})), app::UsageError);
  EXPECT_THROW(parse(with({"--unknown"})), app::UsageError);
  EXPECT_THROW(parse(with({"--rate"})), app::UsageError);
}

TEST(LoadOptions, BoundsAreChecked) {
  for (const auto& bad : std::vector<std::vector<std::string_view>>{
           {"--clients", "0"},       {"--clients", "1025"},    {"--clients", "-1"},
           {"--clients", "2x"},      {"--clients", ""},        {"--duration", "0"},
           {"--duration", "3600.5"}, {"--duration", "-1"},     {"--duration", "nan"},
           {"--duration", "inf"},    {"--rate", "0"},          {"--rate", "1000.01"},
           {"--rate", "1e400"},      {"--watchers", "1021"},   {"--watchers", "-2"},
           {"--meshes", "0"},        {"--meshes", "65"},       {"--mode", "spin"},
           {"--mode", ""},           {"--token", "has space"}, {"--token", "a\r\nX: y"},
           {"--token", ""}}) {
    EXPECT_THROW(parse(with(bad)), app::UsageError) << bad[0] << " " << bad[1];
  }
  // At the bounds.
  EXPECT_EQ(parse(with({"--clients", "1024"})).clients, 1024u);
  EXPECT_EQ(parse(with({"--duration", "3600"})).duration_seconds, 3600.0);
  EXPECT_EQ(parse(with({"--duration", "0.25"})).duration_seconds, 0.25);
  EXPECT_EQ(parse(with({"--rate", "1000"})).rate_hz, 1000.0);
  EXPECT_EQ(parse(with({"--watchers", "1020"})).watchers, 1020u);  // 4 + 1020 = 1024
}

TEST(LoadOptions, ANonLoopbackHostNeedsAllowRemote) {
  for (const char* url :
       {"ws://10.0.0.1:8080", "ws://example.com:8080", "ws://[2001:db8::1]:80", "ws://0.0.0.0:8080",
        "ws://128.0.0.1:1", "ws://localhost.evil.com:1", "ws://[::ffff:10.0.0.1]:1"}) {
    EXPECT_THROW(parse({"--url", url, "--mesh", "b", "--clients", "1", "--duration", "1"}),
                 app::UsageError)
        << url;
    const LoadOptions o =
        parse({"--url", url, "--mesh", "b", "--clients", "1", "--duration", "1", "--allow-remote"});
    EXPECT_TRUE(o.allow_remote) << url;
  }
  for (const char* url : {"ws://127.0.0.1:1", "ws://127.255.3.4:1", "ws://localhost:1",
                          "ws://LocalHost:1", "ws://[::1]:1", "ws://[::ffff:127.0.0.1]:1"}) {
    EXPECT_NO_THROW(parse({"--url", url, "--mesh", "b", "--clients", "1", "--duration", "1"}))
        << url;
  }
}

TEST(LoadOptions, LoopbackHosts) {
  EXPECT_TRUE(is_loopback_host("127.0.0.1"));
  EXPECT_TRUE(is_loopback_host("127.1.2.3"));
  EXPECT_TRUE(is_loopback_host("::1"));
  EXPECT_TRUE(is_loopback_host("localhost"));
  EXPECT_FALSE(is_loopback_host("126.255.255.255"));
  EXPECT_FALSE(is_loopback_host("::"));
  EXPECT_FALSE(is_loopback_host("192.168.0.1"));
  EXPECT_FALSE(is_loopback_host("localhost6"));
  EXPECT_FALSE(is_loopback_host(""));
}

TEST(LoadOptions, Urls) {
  ServerUrl u = parse_server_url("ws://[::1]:9000");
  EXPECT_EQ(u.host, "::1");
  EXPECT_EQ(u.port, 9000);
  EXPECT_EQ(u.host_header(), "[::1]:9000");
  u = parse_server_url("WS://localhost");
  EXPECT_EQ(u.port, 80);
  EXPECT_EQ(u.host_header(), "localhost:80");
  u = parse_server_url("ws://127.0.0.1:8080/");
  EXPECT_EQ(u.ws_target, "/ws");
  u = parse_server_url("ws://127.0.0.1:8080/ws");
  EXPECT_EQ(u.ws_target, "/ws");
  EXPECT_EQ(u.api_prefix, "");
  u = parse_server_url("ws://127.0.0.1:8080/deformd/ws");
  EXPECT_EQ(u.ws_target, "/deformd/ws");
  EXPECT_EQ(u.api_prefix, "/deformd");
  for (const char* bad :
       {"http://127.0.0.1:8080", "wss://127.0.0.1:8080", "127.0.0.1:8080", "ws://", "ws://:80",
        "ws://127.0.0.1:", "ws://127.0.0.1:0", "ws://127.0.0.1:65536", "ws://127.0.0.1:80x",
        "ws://user@127.0.0.1:80", "ws://127.0.0.1:80/ws?mesh=b", "ws://127.0.0.1:80/#x",
        "ws://127.0.0.1:80/other", "ws://[::1:80", "ws://[nothex]:80", "ws://a b:80"}) {
    EXPECT_THROW(parse_server_url(bad), app::UsageError) << bad;
  }
}

TEST(LoadOptions, MeshListsAndUploads) {
  LoadOptions o = parse(with({"--meshes", "1"}));
  EXPECT_EQ(o.meshes, std::vector<std::string>{"bunny"});
  o = parse(
      {"--url", "ws://127.0.0.1:1", "--mesh", "bunny,pillar", "--clients", "2", "--duration", "1"});
  EXPECT_EQ(o.meshes, (std::vector<std::string>{"bunny", "pillar"}));
  o = parse({"--url", "ws://127.0.0.1:1", "--mesh", "bunny,pillar", "--meshes", "2", "--clients",
             "2", "--duration", "1"});
  EXPECT_EQ(o.meshes.size(), 2u);
  // --meshes K without --upload needs K ids.
  EXPECT_THROW(parse(with({"--meshes", "2"})), app::UsageError);
  EXPECT_THROW(parse({"--url", "ws://127.0.0.1:1", "--mesh", "a,b,c", "--meshes", "2", "--clients",
                      "2", "--duration", "1"}),
               app::UsageError);
  for (const char* bad : {"", ",", "a,", ".hidden", "a b", "a/b", "a,a",
                          "x12345678901234567890123456789012345678901234567890123456789012345"}) {
    EXPECT_THROW(
        parse({"--url", "ws://127.0.0.1:1", "--mesh", bad, "--clients", "1", "--duration", "1"}),
        app::UsageError)
        << bad;
  }

  o = parse(with({"--upload", "/data/Bunny.OFF"}));
  EXPECT_EQ(o.upload_file, "/data/Bunny.OFF");
  EXPECT_EQ(o.upload_format, "off");
  EXPECT_EQ(o.meshes, std::vector<std::string>{"bunny"});
  o = parse(with({"--upload", "scan.ply", "--meshes", "3"}));
  EXPECT_EQ(o.upload_format, "ply");
  EXPECT_EQ(o.meshes, (std::vector<std::string>{"bunny-0", "bunny-1", "bunny-2"}));
  EXPECT_THROW(parse(with({"--upload", "mesh.txt"})), app::UsageError);
  EXPECT_THROW(parse(with({"--upload", "dir.obj/mesh"})), app::UsageError);
  EXPECT_THROW(parse(with({"--upload", ""})), app::UsageError);
  EXPECT_THROW(parse({"--url", "ws://127.0.0.1:1", "--mesh", "a,b", "--upload", "m.obj",
                      "--clients", "1", "--duration", "1"}),
               app::UsageError);
  // ID-k must still be an id: 63 characters + "-0" is too long.
  const std::string long_id(63, 'a');
  EXPECT_THROW(parse({"--url", "ws://127.0.0.1:1", "--mesh", long_id, "--upload", "m.obj",
                      "--meshes", "2", "--clients", "1", "--duration", "1"}),
               app::UsageError);
}

TEST(LoadOptions, TokenFromTheEnvironmentUnlessGiven) {
  EXPECT_EQ(parse(with({}), "envtoken-0123456789").token, "envtoken-0123456789");
  EXPECT_EQ(parse(with({"--token", "flagtoken_0123456789"}), "envtoken-0123456789").token,
            "flagtoken_0123456789");
  EXPECT_EQ(parse(with({"--token", "base64+/token=="})).token, "base64+/token==");
  EXPECT_THROW(parse(with({}), "bad token"), app::UsageError);
}

}  // namespace
}  // namespace deformd::load
