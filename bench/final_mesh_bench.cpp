// final_mesh_bench: what the final mesh of a stream (StreamRequest.final_mesh) costs — Draco bytes,
// encode and decode times (encode_draco / decode_draco, the server's job and the client's decode),
// lossless and quantized — against the binary PLY of the same mesh (encode_mesh / parse_mesh),
// the baseline measured in the same run. docs/server.md, "Final mesh", quotes it.
//
// Usage: final_mesh_bench [--bits B]... [--repeat N] [MESH...]
//   (default: 0 and 14 bits; spot-6k, armadillo-86k and igea-269k of ../shared/meshes, and
//   igea-269k four times side by side, ~1.08M triangles). Times are the best of N runs, ms.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <span>
#include <string>
#include <vector>

#include "bench_cli.hpp"
#include "chihat/mesh/draco_codec.hpp"
#include "chihat/mesh/mesh_io.hpp"

namespace {

using namespace chihat;

double best_ms(int repeat, const std::function<void()>& run) {
  double best = 1e300;
  for (int i = 0; i < repeat; ++i) {
    const auto start = std::chrono::steady_clock::now();
    run();
    best = std::min(best, std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count());
  }
  return best;
}

// `copies` translated copies of `mesh` side by side along x: a large mesh with the same local
// structure (vertex and triangle counts times `copies`).
TriangleMesh side_by_side(const TriangleMesh& mesh, int copies) {
  const BoundingBox box = bounding_box(mesh);
  const double step = 1.1 * box.extent().x;
  TriangleMesh out;
  for (int c = 0; c < copies; ++c) {
    const auto offset = static_cast<std::uint32_t>(out.vertices.size());
    for (const Vec3& p : mesh.vertices) out.vertices.push_back({p.x + c * step, p.y, p.z});
    for (const Triangle& t : mesh.triangles) out.triangles.push_back({t[0] + offset, t[1] + offset, t[2] + offset});
  }
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  const std::filesystem::path shared = std::filesystem::path(CHIHAT_SOURCE_DIR) / ".." / "shared" / "meshes";
  std::vector<int> bits_list = {0, 14};
  int repeat = 3;
  std::vector<std::string> paths;
  CLI::App app{"final_mesh_bench: Draco bytes and encode/decode ms of final meshes, against binary PLY"};
  app.add_option("--bits", bits_list, "Position bits (0: lossless)")->check(CLI::Range(0, 30));
  app.add_option("--repeat", repeat, "Runs per figure (the best counts)")->check(CLI::Range(1, 100))->capture_default_str();
  app.add_option("mesh", paths, "Meshes (default: spot-6k, armadillo-86k, igea-269k and igea-269k x4)");
  if (auto status = bench::parse_command_line(app, argc, argv)) return *status;

  struct Named {
    std::string name;
    TriangleMesh mesh;
  };
  std::vector<Named> meshes;
  const bool defaults = paths.empty();
  if (defaults) {
    for (const char* name : {"spot-6k.ply", "armadillo-86k.ply", "igea-269k.ply"}) paths.push_back((shared / name).string());
  }
  for (const std::string& path : paths) {
    auto mesh = read_mesh(path);
    if (!mesh) {
      std::fprintf(stderr, "final_mesh_bench: %s\n", mesh.error().message.c_str());
      return 1;
    }
    meshes.push_back({std::filesystem::path(path).stem().string(), std::move(*mesh)});
  }
  if (defaults) meshes.push_back({"igea-269k x4", side_by_side(meshes.back().mesh, 4)});

  std::printf("%-16s %9s %9s | %12s %8s %8s | %-8s %12s %7s %9s %9s\n", "mesh", "triangles", "vertices", "PLY bytes",
              "enc ms", "dec ms", "Draco", "bytes", "B/tri", "enc ms", "dec ms");
  for (const Named& m : meshes) {
    std::string ply;
    const double ply_encode = best_ms(repeat, [&] { ply = *encode_mesh(m.mesh, MeshFormat::kPly); });
    const double ply_decode = best_ms(repeat, [&] { (void)parse_mesh(ply, MeshFormat::kPly, "ply"); });
    for (const int bits : bits_list) {
      std::string draco;
      const double encode = best_ms(repeat, [&] { draco = *encode_draco(m.mesh, {.position_bits = bits}); });
      const std::span bytes(reinterpret_cast<const std::uint8_t*>(draco.data()), draco.size());
      bool ok = true;
      const double decode = best_ms(repeat, [&] { ok = ok && decode_draco(bytes, m.name).ok(); });
      if (!ok) {
        std::fprintf(stderr, "final_mesh_bench: %s does not decode\n", m.name.c_str());
        return 1;
      }
      const std::string label = bits == 0 ? "lossless" : std::to_string(bits) + " bits";
      std::printf("%-16s %9zu %9zu | %12zu %8.1f %8.1f | %-8s %12zu %7.2f %9.1f %9.1f\n", m.name.c_str(),
                  m.mesh.triangles.size(), m.mesh.vertices.size(), ply.size(), ply_encode, ply_decode, label.c_str(),
                  draco.size(), static_cast<double>(draco.size()) / static_cast<double>(m.mesh.triangles.size()),
                  encode, decode);
    }
  }
  return 0;
}
