// chihat-server's --config reader (server/config_file.hpp): key = value lines and JSON objects
// set the same flags, command-line flags override the file, and malformed files are usage errors.
#include <CLI/CLI.hpp>
#include <gtest/gtest.h>

#include <fstream>
#include <string>
#include <vector>

#include "config_file.hpp"
#include "support/temp_dir.hpp"

namespace {

struct Parsed {
  int port = 8080;
  std::string listen = "127.0.0.1";
  std::vector<std::string> origins;
  bool ok = false;
  std::string error;
};

Parsed parse(const std::string& file_text, std::vector<std::string> extra = {}) {
  chihat::test::TempDir dir;
  const std::string path = (dir.path() / "server.conf").string();
  std::ofstream(path) << file_text;
  CLI::App app;
  app.config_formatter(std::make_shared<chihat::server::JsonOrKeyValueConfig>());
  app.set_config("--config");
  Parsed p;
  app.add_option("--port", p.port);
  app.add_option("--listen", p.listen);
  app.add_option("--cors-origin", p.origins);
  std::vector<std::string> args = {"chihat-server", "--config", path};
  args.insert(args.end(), extra.begin(), extra.end());
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  try {
    app.parse(static_cast<int>(argv.size()), argv.data());
    p.ok = true;
  } catch (const CLI::ParseError& e) {
    p.error = e.what();
  }
  return p;
}

TEST(ConfigFile, KeyValueLines) {
  const Parsed p = parse("port = 9001\nlisten = \"0.0.0.0\"\n");
  ASSERT_TRUE(p.ok) << p.error;
  EXPECT_EQ(p.port, 9001);
  EXPECT_EQ(p.listen, "0.0.0.0");
}

TEST(ConfigFile, JsonObjectWithArrays) {
  const Parsed p = parse(R"(  {"port": 9002, "listen": "::1", "cors-origin": ["http://a", "http://b"]})");
  ASSERT_TRUE(p.ok) << p.error;
  EXPECT_EQ(p.port, 9002);
  EXPECT_EQ(p.listen, "::1");
  EXPECT_EQ(p.origins, (std::vector<std::string>{"http://a", "http://b"}));
}

TEST(ConfigFile, FlagsOverrideTheFile) {
  const Parsed p = parse(R"({"port": 9003})", {"--port", "9004"});
  ASSERT_TRUE(p.ok) << p.error;
  EXPECT_EQ(p.port, 9004);
}

TEST(ConfigFile, MalformedJsonAndNestedObjectsAreErrors) {
  EXPECT_FALSE(parse(R"({"port": )").ok);
  const Parsed nested = parse(R"({"port": {"value": 1}})");
  EXPECT_FALSE(nested.ok);
  EXPECT_NE(nested.error.find("values must be strings"), std::string::npos) << nested.error;
}

}  // namespace
