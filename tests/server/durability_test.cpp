// Durability on one machine (issue 18): PUT, PATCH and DELETE answered 201/200/204 survive a
// SIGKILL and a restart with the same flags (--data-dir, by default CACHE-DIR/catalog), laid over
// a read-only --models; a damaged catalog file is reported by name and skipped, never served;
// without a data directory the answers say the write is memory only.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>

#include <nlohmann/json.hpp>

#include "chihat/mesh/mesh_check.hpp"
#include "net_test_client.hpp"
#include "server_child.hpp"
#include "support/temp_dir.hpp"
#include "support/test_support.hpp"

namespace chihat::server {
namespace {

using namespace test::net_test_names;
using chihat::test::TempDir;
using json = nlohmann::json;
using test::read_file;
using test::reference;
using test::write;
namespace fs = std::filesystem;

// A --models directory holding the unit cube, the tetrahedron and the icosphere.
fs::path make_models(const TempDir& dir) {
  const fs::path models = dir / "models";
  fs::create_directories(models);
  for (const char* name : {"unit-cube.off", "tetrahedron.off", "icosphere2.off"}) {
    fs::copy_file(reference(name), models / name);
  }
  return models;
}

std::string content_hash(std::uint16_t port, const std::string& id) {
  const HttpResult r = http_request(port, http::verb::get, "/v1/models/" + id);
  if (r.status() != 200) return "status " + std::to_string(r.status());
  return json::parse(r.response.body())["content_hash"].get<std::string>();
}

// Moves vertex 0 of the icosphere 1 % outward: still a solid inside its frame.
std::string icosphere_edit() {
  auto solid = load_solid(reference("icosphere2.off"));
  EXPECT_TRUE(solid.ok());
  const Vec3 p = solid->mesh.vertices[0];
  return json{{"moved_vertices", json::array({json{{"vertex", 0}, {"position", {p.x * 1.01, p.y * 1.01, p.z * 1.01}}}})}}
      .dump();
}

TEST(Durability, UploadEditAndDeleteSurviveSigkillAndRestart) {
  TempDir dir("chihat-durability-");
  const fs::path models = make_models(dir);
  const std::vector<std::string> flags = {"--models", models.string(), "--cache-dir", (dir / "cache").string()};
  std::string uploaded_hash, edited_hash;
  {
    test::ServerChild server(flags, dir / "server.log");
    ASSERT_NE(server.port(), 0) << server.log();
    const HttpResult put = write(server.port(), http::verb::put, "/v1/models/uploaded?name=knight",
                                 read_file(reference("knight-1k.ply")));
    ASSERT_EQ(put.status(), 201) << put.response.body();
    EXPECT_EQ(put.response["Chihat-Durability"], "disk");
    EXPECT_EQ(json::parse(put.response.body())["durability"], "disk");
    uploaded_hash = json::parse(put.response.body())["content_hash"];

    const HttpResult patch = write(server.port(), http::verb::patch, "/v1/models/icosphere2", icosphere_edit());
    ASSERT_EQ(patch.status(), 200) << patch.response.body();
    EXPECT_EQ(patch.response["Chihat-Durability"], "disk");
    edited_hash = json::parse(patch.response.body())["content_hash"];

    const HttpResult del = write(server.port(), http::verb::delete_, "/v1/models/tetrahedron");
    ASSERT_EQ(del.status(), 204);
    EXPECT_EQ(del.response["Chihat-Durability"], "disk");
    server.kill9();  // right after the acknowledgements: no clean shutdown
  }
  test::ServerChild restarted(flags, dir / "server.log");
  ASSERT_NE(restarted.port(), 0) << restarted.log();
  EXPECT_EQ(content_hash(restarted.port(), "uploaded"), uploaded_hash);
  EXPECT_EQ(content_hash(restarted.port(), "icosphere2"), edited_hash);
  EXPECT_EQ(http_request(restarted.port(), http::verb::get, "/v1/models/tetrahedron").status(), 404u);
  EXPECT_NE(content_hash(restarted.port(), "unit-cube").substr(0, 6), "status");
  const json upload = json::parse(http_request(restarted.port(), http::verb::get, "/v1/models/uploaded").response.body());
  EXPECT_EQ(upload["name"], "knight");
  // --models itself is untouched: the deletion is a tombstone in the data directory.
  EXPECT_TRUE(fs::exists(models / "tetrahedron.off"));
  EXPECT_TRUE(fs::exists(dir / "cache" / "catalog" / "tetrahedron.chm"));
  EXPECT_NE(restarted.log().find("catalog: 2 model(s) written earlier and 1 deletion(s) restored"), std::string::npos)
      << restarted.log();

  // A later upload replaces the tombstone, and a delete of the upload is kept too.
  ASSERT_EQ(write(restarted.port(), http::verb::put, "/v1/models/tetrahedron", read_file(reference("tetrahedron.off")))
                .status(),
            201u);
  ASSERT_EQ(write(restarted.port(), http::verb::delete_, "/v1/models/uploaded").status(), 204u);
  restarted.kill9();
  test::ServerChild third(flags, dir / "server.log");
  ASSERT_NE(third.port(), 0);
  EXPECT_EQ(http_request(third.port(), http::verb::get, "/v1/models/tetrahedron").status(), 200u);
  EXPECT_EQ(http_request(third.port(), http::verb::get, "/v1/models/uploaded").status(), 404u);
}

TEST(Durability, DamagedCatalogFilesAreReportedAndSkipped) {
  TempDir dir("chihat-durability-");
  const fs::path models = make_models(dir);
  const fs::path data = dir / "data";
  const std::vector<std::string> flags = {"--models", models.string(), "--data-dir", data.string()};
  {
    test::ServerChild server(flags, dir / "server.log");
    ASSERT_NE(server.port(), 0) << server.log();
    for (const char* id : {"flipped", "torn", "whole"}) {
      ASSERT_EQ(write(server.port(), http::verb::put, std::string("/v1/models/") + id,
                      read_file(reference("torus-32x16.off")))
                    .status(),
                201u);
    }
    ASSERT_EQ(write(server.port(), http::verb::put, "/v1/models/unit-cube", read_file(reference("torus-32x16.off")))
                  .status(),
              200u);
    server.kill9();
  }
  // One bit flipped in the middle, one file cut short, and the record replacing a --models file.
  {
    std::fstream f(data / "flipped.chm", std::ios::in | std::ios::out | std::ios::binary);
    f.seekg(200);
    char c = 0;
    f.read(&c, 1);
    c ^= 0x10;
    f.seekp(200);
    f.write(&c, 1);
  }
  fs::resize_file(data / "torn.chm", fs::file_size(data / "torn.chm") / 2);
  fs::resize_file(data / "unit-cube.chm", 10);
  test::ServerChild restarted(flags, dir / "server.log");
  ASSERT_NE(restarted.port(), 0) << restarted.log();
  const std::string log = restarted.log();
  EXPECT_NE(log.find("catalog: skipping " + (data / "flipped.chm").string() + ": catalog record: checksum mismatch"),
            std::string::npos)
      << log;
  EXPECT_NE(log.find("catalog: skipping " + (data / "torn.chm").string() + ": catalog record: header says"),
            std::string::npos)
      << log;
  EXPECT_NE(log.find("catalog: skipping " + (data / "unit-cube.chm").string() + ": catalog record: 10 bytes"),
            std::string::npos)
      << log;
  EXPECT_EQ(http_request(restarted.port(), http::verb::get, "/v1/models/flipped").status(), 404u);
  EXPECT_EQ(http_request(restarted.port(), http::verb::get, "/v1/models/torn").status(), 404u);
  EXPECT_EQ(http_request(restarted.port(), http::verb::get, "/v1/models/whole").status(), 200u);
  // The damaged upload over unit-cube is skipped: --models' own file is what is served.
  auto cube = load_solid(reference("unit-cube.off"));
  ASSERT_TRUE(cube.ok());
  const json info = json::parse(http_request(restarted.port(), http::verb::get, "/v1/models/unit-cube").response.body());
  EXPECT_EQ(info["triangles"], cube->report.triangles);
  // The next write to a damaged id replaces its file.
  ASSERT_EQ(write(restarted.port(), http::verb::put, "/v1/models/torn", read_file(reference("icosphere2.off"))).status(),
            201u);
}

TEST(Durability, AnUnusableDataDirectoryStopsTheServerAtStart) {
  // Writes that could not be kept must not be accepted: exit 2 naming the directory.
  TempDir dir("chihat-durability-");
  std::ofstream(dir / "file") << "x";
  chihat::test::SpawnOptions merged;
  merged.stderr_on_stdout = true;
  const std::string data = (dir / "file" / "data").string();
  chihat::test::ChildProcess server(chihat::test::command_line(CHIHAT_SERVER_PATH, {"--data-dir", data}), merged);
  EXPECT_EQ(server.collect_until_exit(std::chrono::seconds(20)), 2);
  EXPECT_NE(server.output().find("--data-dir: " + data + ": cannot create the data directory"), std::string::npos)
      << server.output();
}

TEST(Durability, WithoutADataDirectoryWritesSayTheyAreMemoryOnly) {
  TempDir dir("chihat-durability-");
  const fs::path models = make_models(dir);
  test::ServerChild server({"--models", models.string()}, dir / "server.log");
  ASSERT_NE(server.port(), 0) << server.log();
  const HttpResult put =
      write(server.port(), http::verb::put, "/v1/models/uploaded", read_file(reference("tetrahedron.off")));
  ASSERT_EQ(put.status(), 201u);
  EXPECT_EQ(put.response["Chihat-Durability"], "memory");
  EXPECT_EQ(json::parse(put.response.body())["durability"], "memory");
  const HttpResult del = write(server.port(), http::verb::delete_, "/v1/models/uploaded");
  EXPECT_EQ(del.response["Chihat-Durability"], "memory");
  EXPECT_NE(server.log().find("memory only"), std::string::npos);
}

}  // namespace
}  // namespace chihat::server
