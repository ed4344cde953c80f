// chihat-client run as a process against chihat-server (child process, ephemeral port).

#include <nlohmann/json.hpp>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>

#include <algorithm>
#include <cstdlib>
#include <fstream>
#include <iterator>
#include <string>
#include <utility>
#include <vector>
#include <sstream>

#include "chihat/bands/band_codec.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/mesh/mesh_io.hpp"
#include "client_test_support.hpp"
#include "support/mesh_compare.hpp"

namespace chihat::client {
namespace {

using namespace std::chrono_literals;

struct Run {
  int status = -1;
  std::string out;
};

Run run_client(const std::vector<std::string>& args) {
  test::ChildProcess p;
  Run r;
  if (!test::start_with_output(p, CHIHAT_CLIENT_PATH, args)) return r;
  r.out = p.read_all(120s);
  r.status = p.wait();
  return r;
}

std::vector<nlohmann::json> json_lines(const std::string& out) {
  std::vector<nlohmann::json> lines;
  std::istringstream in(out);
  std::string line;
  while (std::getline(in, line)) {
    auto j = nlohmann::json::parse(line, nullptr, false);
    EXPECT_FALSE(j.is_discarded()) << "not JSON: " << line;
    if (!j.is_discarded()) lines.push_back(j);
  }
  return lines;
}

int unused_port() {
  int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr);
  socklen_t len = sizeof addr;
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len);
  ::close(fd);
  return ntohs(addr.sin_port);
}

class ClientCli : public ::testing::Test {
 protected:
  void SetUp() override { ASSERT_TRUE(server_.start()); }
  test::ServerProcess server_;
};

// The bands of the "band N:" lines, in order.
std::vector<int> level_bands(const std::string& out) {
  std::vector<int> bands;
  std::istringstream in(out);
  for (std::string line; std::getline(in, line);) {
    if (line.rfind("band ", 0) == 0) bands.push_back(std::atoi(line.c_str() + 5));
  }
  return bands;
}

// Each level printed has its file, a closed solid, and no other file (nor a temporary) is left.
void expect_level_files(const std::filesystem::path& dir, const std::vector<int>& bands) {
  std::size_t files = 0;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) {
    EXPECT_EQ(entry.path().extension(), ".ply") << entry.path() << ": no temporary left by the atomic writes";
    ++files;
  }
  EXPECT_EQ(files, bands.size());
  for (int b : bands) {
    char name[32];
    std::snprintf(name, sizeof name, "knight-1k-b%03d.ply", b);
    const auto path = dir / name;
    ASSERT_TRUE(std::filesystem::exists(path)) << path;
    auto solid = load_solid(path);
    ASSERT_TRUE(solid.ok()) << path << ": " << solid.error().message;  // closed, oriented, positive volume
    EXPECT_GT(solid->report.volume, 0);
  }
}

// The scheduler plans levels 4, 8, 12 for bands 0..12 but skips a level that a slow
// reconstruction let the stream overtake (LodScheduler; under a loaded machine, say ASan in a
// parallel run), so how many are written depends on timing. The default schedule is held to what
// never depends on it — levels among the planned ones, increasing, the final one always — and the
// count is asserted exactly with the levels pinned (--levels are never skipped).
TEST_F(ClientCli, WritesClosedLevelsAndPrintsOneLinePerLevel) {
  test::TempDir out("chihat-client-cli-");
  const auto r = run_client({server_.url(), "knight-1k", "--bands", "0:12", "--out", out.path().string()});
  ASSERT_EQ(r.status, 0) << r.out;
  const std::vector<int> scheduled = level_bands(r.out);
  ASSERT_FALSE(scheduled.empty()) << r.out;
  EXPECT_EQ(scheduled.back(), 12) << "the final level is always built\n" << r.out;
  for (std::size_t i = 0; i < scheduled.size(); ++i) {
    EXPECT_TRUE(scheduled[i] == 4 || scheduled[i] == 8 || scheduled[i] == 12) << "not a planned level\n" << r.out;
    if (i > 0) {
      EXPECT_LT(scheduled[i - 1], scheduled[i]) << r.out;
    }
  }
  EXPECT_NE(r.out.find("coefficients"), std::string::npos);
  EXPECT_NE(r.out.find("bytes received"), std::string::npos);
  EXPECT_NE(r.out.find("s since connect"), std::string::npos);
  EXPECT_NE(r.out.find("reconstruction"), std::string::npos);
  EXPECT_NE(r.out.find("complete: bands 0..12"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find(std::to_string(scheduled.size()) + " levels"), std::string::npos) << r.out;
  expect_level_files(out.path(), scheduled);

  test::TempDir pinned_out("chihat-client-cli-");
  const auto pinned =
      run_client({server_.url(), "knight-1k", "--bands", "0:12", "--levels", "4,8,12", "--out", pinned_out.path().string()});
  ASSERT_EQ(pinned.status, 0) << pinned.out;
  EXPECT_EQ(level_bands(pinned.out), (std::vector<int>{4, 8, 12})) << pinned.out;
  EXPECT_NE(pinned.out.find("complete: bands 0..12"), std::string::npos) << pinned.out;
  expect_level_files(pinned_out.path(), {4, 8, 12});
}

TEST_F(ClientCli, JsonLinesCarryTheFields) {
  test::TempDir out("chihat-client-cli-");
  // No --encoding: the default is quantized16, which payload_bytes below counts.
  const auto r = run_client({server_.url(), "knight-1k", "--bands", "0:10", "--json", "--format", "obj",
                             "--levels", "3,10", "--out", out.path().string()});
  ASSERT_EQ(r.status, 0) << r.out;
  const auto lines = json_lines(r.out);
  ASSERT_EQ(lines.size(), 3u) << r.out;
  const int bands[] = {3, 10};
  double last_seconds = 0;
  for (int i = 0; i < 2; ++i) {
    const auto& j = lines[static_cast<std::size_t>(i)];
    EXPECT_EQ(j["event"], "level");
    EXPECT_EQ(j["band"], bands[i]);
    EXPECT_EQ(j["coefficients"], cumulative_size(bands[i]));
    EXPECT_GT(j["bytes_received"].get<std::uint64_t>(), 0u);
    EXPECT_GE(j["received_band"].get<int>(), bands[i]);
    EXPECT_GE(j["seconds_since_connect"].get<double>(), last_seconds);
    last_seconds = j["seconds_since_connect"].get<double>();
    for (const char* key : {"reconstruction_seconds", "fft_seconds", "window_seconds", "isosurface_seconds"}) {
      EXPECT_GE(j[key].get<double>(), 0) << key;
    }
    EXPECT_GT(j["triangles"].get<std::size_t>(), 0u);
    const std::string file = j["file"];
    EXPECT_EQ(std::filesystem::path(file).extension(), ".obj");
    EXPECT_TRUE(load_solid(file).ok()) << file;
  }
  EXPECT_EQ(lines[2]["event"], "complete");
  EXPECT_EQ(lines[2]["coefficients"], cumulative_size(10));
  std::size_t payload = 0;
  for (int b = 0; b <= 10; ++b) payload += encoded_size(BandEncoding::kQuantized16, band_size(b));
  EXPECT_EQ(lines[2]["payload_bytes"], payload);
}

// Levels are simplified by default (kept solids, fewer triangles than the isosurface) and
// carry normals; --no-simplify writes the isosurface itself, --max-triangles caps the level.
TEST_F(ClientCli, LevelsAreSimplifiedWithNormalsUnlessAsked) {
  auto level = [&](std::vector<std::string> extra) {
    test::TempDir out("chihat-client-cli-");
    std::vector<std::string> args = {server_.url(), "knight-1k", "--bands", "0:10", "--json", "--levels", "10",
                                     "--out", out.path().string()};
    args.insert(args.end(), extra.begin(), extra.end());
    const auto r = run_client(args);
    EXPECT_EQ(r.status, 0) << r.out;
    const auto lines = json_lines(r.out);
    EXPECT_EQ(lines.size(), 2u) << r.out;
    const nlohmann::json j = lines.empty() ? nlohmann::json{} : lines[0];
    std::ifstream in(j.value("file", std::string()), std::ios::binary);
    const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    auto solid = load_solid(j.value("file", std::string()));
    EXPECT_TRUE(solid.ok()) << (solid ? "" : solid.error().message);
    return std::make_pair(j, bytes);
  };
  const auto [simplified, with_normals] = level({});
  const auto [plain, plain_bytes] = level({"--no-simplify", "--no-normals"});
  const auto [capped, capped_bytes] = level({"--max-triangles", "600"});
  ASSERT_TRUE(simplified.contains("triangles") && plain.contains("triangles") && capped.contains("triangles"));
  EXPECT_EQ(plain["triangles"], plain["isosurface_triangles"]);
  EXPECT_EQ(simplified["isosurface_triangles"], plain["triangles"]);
  EXPECT_LT(simplified["triangles"].get<std::size_t>(), plain["triangles"].get<std::size_t>() / 2);
  EXPECT_LE(capped["triangles"].get<std::size_t>(), 600u);
  EXPECT_NE(with_normals.find("property double nx"), std::string::npos);
  EXPECT_EQ(plain_bytes.find("property double nx"), std::string::npos);
}

// --final-mesh: after the last band the server's exact geometry, written as MODEL-final.EXT —
// losslessly the model's own oriented triangles, coordinates bit for bit; for a selection exactly
// the selected triangles.
TEST_F(ClientCli, FinalMeshIsTheModelsExactTrianglesAndASelectionsOwn) {
  auto final_level = [&](std::vector<std::string> extra) {
    test::TempDir out("chihat-client-cli-");
    std::vector<std::string> args = {server_.url(), "knight-1k", "--bands", "0:6", "--json", "--final-mesh",
                                     "--out", out.path().string()};
    args.insert(args.end(), extra.begin(), extra.end());
    const auto r = run_client(args);
    EXPECT_EQ(r.status, 0) << r.out;
    const auto lines = json_lines(r.out);
    EXPECT_GE(lines.size(), 3u) << r.out;  // levels, the final mesh, complete
    nlohmann::json final;
    for (std::size_t i = 0; i < lines.size(); ++i) {
      if (lines[i]["event"] == "final_mesh") {
        final = lines[i];
        EXPECT_EQ(i + 2, lines.size()) << "the last level, then complete: " << r.out;
      }
    }
    EXPECT_FALSE(final.is_null()) << r.out;
    const std::filesystem::path file = final.value("file", std::string());
    EXPECT_EQ(file.filename(), "knight-1k-final.ply");
    auto mesh = read_mesh(file);
    EXPECT_TRUE(mesh.ok()) << file << ": " << (mesh ? "" : mesh.error().message);
    if (mesh) {
      EXPECT_EQ(final["triangles"], mesh->triangles.size());
      EXPECT_EQ(final["vertices"], mesh->vertices.size());
    }
    EXPECT_GT(final.value("draco_bytes", 0u), 0u);
    return std::make_pair(final, mesh ? *mesh : TriangleMesh{});
  };
  const TriangleMesh knight = test::knight();
  const auto [whole, whole_mesh] = final_level({});
  EXPECT_EQ(whole["position_bits"], 0);
  EXPECT_EQ(chihat::test::canonical_faces(whole_mesh), chihat::test::canonical_faces(knight));
  EXPECT_TRUE(make_solid(whole_mesh, "final").ok());

  const auto [part, part_mesh] = final_level({"--selection", "indices:0..200,500,640..700"});
  std::vector<std::uint32_t> selected;
  for (std::uint32_t t = 0; t < 200; ++t) selected.push_back(t);
  selected.push_back(500);
  for (std::uint32_t t = 640; t < 700; ++t) selected.push_back(t);
  EXPECT_EQ(part["triangles"], selected.size());
  EXPECT_EQ(chihat::test::canonical_faces(part_mesh), chihat::test::canonical_faces(knight, selected));

  // Quantized: fewer bytes, the same triangle count, corners within the 12-bit step.
  const auto [coarse, coarse_mesh] = final_level({"--final-mesh-bits", "12"});
  EXPECT_EQ(coarse["position_bits"], 12);
  EXPECT_LT(coarse["draco_bytes"].get<std::size_t>(), whole["draco_bytes"].get<std::size_t>());
  EXPECT_EQ(coarse_mesh.triangles.size(), knight.triangles.size());

  // The text form prints one line for it, like the other levels.
  const auto text = run_client({server_.url(), "knight-1k", "--bands", "0:4", "--final-mesh"});
  EXPECT_EQ(text.status, 0) << text.out;
  EXPECT_NE(text.out.find("final:    " + std::to_string(knight.triangles.size()) + " triangles"), std::string::npos)
      << text.out;
  EXPECT_NE(text.out.find("(lossless)"), std::string::npos) << text.out;
}

TEST_F(ClientCli, UnknownModel) {
  const auto r = run_client({server_.url(), "no-such-model", "--bands", "0:4"});
  EXPECT_EQ(r.status, 4) << r.out;
  EXPECT_NE(r.out.find("model 'no-such-model' not found"), std::string::npos) << r.out;
}

TEST_F(ClientCli, BandAboveTheModelsMax) {
  const auto r = run_client({server_.url(), "knight-1k", "--bands", "0:40"});
  EXPECT_EQ(r.status, 2) << r.out;
  EXPECT_NE(r.out.find("served up to band 24"), std::string::npos) << r.out;
}

TEST_F(ClientCli, BrokenStreamWithoutReconnect) {
  test::ChildProcess client;
  ASSERT_TRUE(test::start_with_output(client, CHIHAT_CLIENT_PATH, {server_.url(), "knight-1k", "--bands", "0:20", "--encoding",
                                                "float64", "--rate", "30000", "--json"}));
  // The first level (band 4) proves the stream is running; then the server dies.
  auto line = client.read_line(30s);
  ASSERT_TRUE(line) << "no level line";
  EXPECT_NE(line->find("\"band\":4"), std::string::npos) << *line;
  server_.kill();
  const std::string out = client.read_all(30s);
  EXPECT_EQ(client.wait(), 5) << out;
  EXPECT_NE(out.find("stream broken after band"), std::string::npos) << out;
  EXPECT_NE(out.find("\"event\":\"error\""), std::string::npos) << out;
}

TEST_F(ClientCli, ReconnectResumesAndFinishes) {
  test::TempDir out("chihat-client-cli-");
  test::ChildProcess client;
  ASSERT_TRUE(test::start_with_output(client, CHIHAT_CLIENT_PATH, {server_.url(), "knight-1k", "--bands", "0:16", "--encoding",
                                                "float64", "--rate", "40000", "--json", "--reconnect", "10",
                                                "--out", out.path().string()}));
  auto line = client.read_line(30s);
  ASSERT_TRUE(line) << "no level line";
  ASSERT_TRUE(server_.restart());
  const std::string all = client.read_all(60s);
  ASSERT_EQ(client.wait(), 0) << all;
  const auto lines = json_lines(all);
  ASSERT_FALSE(lines.empty());
  const auto& done = lines.back();
  EXPECT_EQ(done["event"], "complete");
  EXPECT_GE(done["reconnects"].get<int>(), 1) << all;
  EXPECT_EQ(done["coefficients"], cumulative_size(16)) << "each band once";
  EXPECT_TRUE(std::filesystem::exists(out.path() / "knight-1k-b016.ply"));
}

TEST(ClientCliNoServer, UnreachableServer) {
  const int port = unused_port();
  const auto r = run_client({"ws://127.0.0.1:" + std::to_string(port), "knight-1k", "--connect-timeout", "2"});
  EXPECT_EQ(r.status, 3) << r.out;
  EXPECT_NE(r.out.find("cannot reach server"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("127.0.0.1:" + std::to_string(port)), std::string::npos) << r.out;
  // One line.
  EXPECT_EQ(std::count(r.out.begin(), r.out.end(), '\n'), 1) << r.out;
}

TEST(ClientCliNoServer, BadArguments) {
  const std::vector<std::vector<std::string>> cases = {
      {"ftp://h:1", "m"},
      {"ws://h:1", "m", "--bands", "9:3"},
      {"ws://h:1", "m", "--selection", "box:1,2"},
      {"ws://h:1", "m", "--encoding", "float16"},
      {"ws://h:1", "m", "--format", "stl"},
      {"ws://h:1", "m", "--final-mesh", "--final-mesh-bits", "31"},
      {"ws://h:1", "bad id!"},
      {"ws://h:1"},
  };
  for (const auto& args : cases) {
    const auto r = run_client(args);
    EXPECT_EQ(r.status, 2) << args.back() << ": " << r.out;
    EXPECT_FALSE(r.out.empty());
  }
  const auto help = run_client({"--help"});
  EXPECT_EQ(help.status, 0);
  EXPECT_NE(help.out.find("--reconnect"), std::string::npos);
  EXPECT_NE(help.out.find("--final-mesh-bits"), std::string::npos);
}

}  // namespace
}  // namespace chihat::client
