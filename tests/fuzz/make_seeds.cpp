// chihat_fuzz_seeds OUT_DIR: writes the seed corpora of the fuzz targets into OUT_DIR/<target>/,
// from the real meshes of tests/data/reference (the small ones) and the hostile files of
// tests/data/bad, and from valid messages made by the library and the server core: every mesh
// in each format variant the readers accept (OBJ, OFF, PLY ascii / binary LE double and float /
// binary BE, STL ascii / binary), ClientMessages of every kind and selection, Bands of every
// encoding computed by the Service, the meshes Draco-encoded (lossless and 14 bits), and HTTP
// requests for every endpoint. Regenerated on every
// scripts/fuzz run; only the output of the fuzzers' own discoveries accumulates beside it.
#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "chihat/bands/band_codec.hpp"
#include "chihat/mesh/draco_codec.hpp"
#include "chihat/mesh/mesh_io.hpp"
#include "chihat/v1/chihat.pb.h"
#include "chihat/wire/wire.hpp"
#include "core/catalog_record.hpp"
#include "core/model_wire.hpp"
#include "fuzz_support.hpp"
#include "support/client_messages.hpp"

using namespace chihat;
namespace fs = std::filesystem;

namespace {

fs::path out_dir;
int written = 0;

void put(const std::string& target, const std::string& name, const std::string& bytes) {
  fs::create_directories(out_dir / target);
  std::ofstream(out_dir / target / name, std::ios::binary) << bytes;
  ++written;
}

std::string read(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

std::string g17(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

template <class T>
void append_raw(std::string& out, T value, bool big_endian = false) {
  char bytes[sizeof(T)];
  std::memcpy(bytes, &value, sizeof(T));
  if (big_endian) std::reverse(bytes, bytes + sizeof(T));
  out.append(bytes, sizeof(T));
}

std::string off(const TriangleMesh& m) {
  std::string s = "OFF\n" + std::to_string(m.vertices.size()) + " " + std::to_string(m.triangles.size()) + " 0\n";
  for (const Vec3& v : m.vertices) s += g17(v.x) + " " + g17(v.y) + " " + g17(v.z) + "\n";
  for (const Triangle& t : m.triangles) s += "3 " + std::to_string(t[0]) + " " + std::to_string(t[1]) + " " + std::to_string(t[2]) + "\n";
  return s;
}

std::string ply_ascii(const TriangleMesh& m, bool as_float) {
  const char* type = as_float ? "float" : "double";
  std::string s = "ply\nformat ascii 1.0\ncomment chihat fuzz seed\nelement vertex " + std::to_string(m.vertices.size()) +
                  "\nproperty " + type + " x\nproperty " + type + " y\nproperty " + type + " z\nelement face " +
                  std::to_string(m.triangles.size()) + "\nproperty list uchar int vertex_indices\nend_header\n";
  for (const Vec3& v : m.vertices) s += g17(v.x) + " " + g17(v.y) + " " + g17(v.z) + "\n";
  for (const Triangle& t : m.triangles) s += "3 " + std::to_string(t[0]) + " " + std::to_string(t[1]) + " " + std::to_string(t[2]) + "\n";
  return s;
}

std::string ply_big_endian(const TriangleMesh& m) {
  std::string s = "ply\nformat binary_big_endian 1.0\nelement vertex " + std::to_string(m.vertices.size()) +
                  "\nproperty float x\nproperty float y\nproperty float z\nelement face " + std::to_string(m.triangles.size()) +
                  "\nproperty list uchar uint vertex_indices\nend_header\n";
  for (const Vec3& v : m.vertices) {
    for (double c : {v.x, v.y, v.z}) append_raw(s, static_cast<float>(c), true);
  }
  for (const Triangle& t : m.triangles) {
    s += '\3';
    for (std::uint32_t i : t) append_raw(s, i, true);
  }
  return s;
}

std::string stl_ascii(const TriangleMesh& m) {
  std::string s = "solid seed\n";
  for (const Triangle& t : m.triangles) {
    s += "  facet normal 0 0 0\n    outer loop\n";
    for (std::uint32_t i : t) {
      const Vec3& v = m.vertices[i];
      s += "      vertex " + g17(v.x) + " " + g17(v.y) + " " + g17(v.z) + "\n";
    }
    s += "    endloop\n  endfacet\n";
  }
  return s + "endsolid seed\n";
}

std::string stl_binary(const TriangleMesh& m) {
  std::string s(80, ' ');
  s.replace(0, 15, "chihat fuzz seed");
  append_raw(s, static_cast<std::uint32_t>(m.triangles.size()));
  for (const Triangle& t : m.triangles) {
    for (int k = 0; k < 3; ++k) append_raw(s, 0.0f);
    for (std::uint32_t i : t) {
      for (double c : {m.vertices[i].x, m.vertices[i].y, m.vertices[i].z}) append_raw(s, static_cast<float>(c));
    }
    append_raw(s, std::uint16_t{0});
  }
  return s;
}

void mesh_seeds() {
  const fs::path data = CHIHAT_FUZZ_DATA_DIR;
  for (const char* name : {"unit-cube.off", "tetrahedron.off", "rotated-box.off", "polycube-t.off", "icosphere2.off"}) {
    auto mesh = read_mesh(data / "reference" / name);
    if (!mesh) {
      std::cerr << "chihat_fuzz_seeds: " << mesh.error().message << "\n";
      std::exit(1);
    }
    const std::string stem = fs::path(name).stem().string();
    put("fuzz_mesh_off", stem + ".off", read(data / "reference" / name));
    put("fuzz_mesh_off", stem + "-g17.off", off(*mesh));
    put("fuzz_mesh_obj", stem + ".obj", *encode_mesh(*mesh, MeshFormat::kObj));
    put("fuzz_mesh_ply_ascii", stem + "-double.ply", ply_ascii(*mesh, false));
    put("fuzz_mesh_ply_ascii", stem + "-float.ply", ply_ascii(*mesh, true));
    put("fuzz_mesh_ply_binary", stem + "-le-double.ply", *encode_mesh(*mesh, MeshFormat::kPly));
    put("fuzz_mesh_ply_binary", stem + "-le-float.ply", *encode_mesh(*mesh, MeshFormat::kPly, true));
    put("fuzz_mesh_ply_binary", stem + "-be-float.ply", ply_big_endian(*mesh));
    for (const int bits : {0, 14}) {
      auto draco = encode_draco(*mesh, {.position_bits = bits});
      fuzz::require(draco.ok(), "seed encode_draco");
      put("fuzz_draco", stem + "-" + std::to_string(bits) + "bits.drc", *draco);
    }
    put("fuzz_mesh_stl_ascii", stem + ".stl", stl_ascii(*mesh));
    put("fuzz_mesh_stl_binary", stem + ".stl", stl_binary(*mesh));
    auto frame = ModelFrame::around(bounding_box(*mesh));
    if (frame) put("fuzz_catalog_record", stem + ".chm", server::encode_catalog_record(stem, name, *frame, *mesh));
  }
  put("fuzz_catalog_record", "tombstone.chm", server::encode_catalog_tombstone("deleted-id"));
  // The hostile files go to the reader of their extension (all of them to the sniffing OBJ path
  // is pointless: each reader refuses other formats at the first line).
  for (const auto& entry : fs::directory_iterator(data / "bad")) {
    const std::string ext = entry.path().extension().string();
    const std::string file = entry.path().filename().string();
    const std::string bytes = read(entry.path());
    if (ext == ".off") put("fuzz_mesh_off", "bad-" + file, bytes);
    if (ext == ".obj") put("fuzz_mesh_obj", "bad-" + file, bytes);
    if (ext == ".ply") {
      put("fuzz_mesh_ply_ascii", "bad-" + file, bytes);
      put("fuzz_mesh_ply_binary", "bad-" + file, bytes);
    }
    if (ext == ".stl") {
      put("fuzz_mesh_stl_ascii", "bad-" + file, bytes);
      put("fuzz_mesh_stl_binary", "bad-" + file, bytes);
    }
  }
}

void message_seeds() {
  std::vector<v1::ClientMessage> client;
  client.push_back(test::stream_request(1, "cube", 0, 3, v1::ENCODING_FLOAT64));
  client.push_back(test::stream_request(2, "tet", 1, 2, v1::ENCODING_FLOAT32));
  client.push_back(test::stream_request(3, "cube", 2, 2, v1::ENCODING_QUANTIZED16));
  client.push_back(test::stream_request(4, "tet", 3, 1, v1::ENCODING_UNSPECIFIED));
  client.push_back(test::stream_request(5, "cube", 0, 999, v1::ENCODING_FLOAT64));
  {
    auto m = test::stream_request(6, "cube", 0, 2, v1::ENCODING_FLOAT64);
    auto* t = m.mutable_stream_request()->mutable_selection()->mutable_triangles();
    for (std::uint32_t i : {0u, 3u, 5u}) t->add_indices(i);
    auto* range = t->add_ranges();
    range->set_begin(6);
    range->set_end(11);
    client.push_back(m);
  }
  {
    auto m = test::stream_request(7, "cube", 1, 1, v1::ENCODING_FLOAT32);
    auto* box = m.mutable_stream_request()->mutable_selection()->mutable_box();
    box->mutable_min()->set_x(-1);
    box->mutable_min()->set_y(-1);
    box->mutable_min()->set_z(0.4);
    box->mutable_max()->set_x(2);
    box->mutable_max()->set_y(2);
    box->mutable_max()->set_z(2);
    client.push_back(m);
  }
  {
    auto m = test::stream_request(8, "tet", 0, 1, v1::ENCODING_FLOAT64);
    auto* sphere = m.mutable_stream_request()->mutable_selection()->mutable_sphere();
    sphere->mutable_centre()->set_x(0.2);
    sphere->set_radius(0.5);
    client.push_back(m);
  }
  {
    auto m = test::stream_request(9, "cube", 0, 1, v1::ENCODING_FLOAT64);
    auto* f = m.mutable_stream_request()->mutable_selection()->mutable_frustum();
    f->mutable_eye()->set_z(5);
    f->mutable_direction()->set_z(-1);
    f->mutable_up()->set_y(1);
    f->set_vertical_fov_degrees(60);
    f->set_aspect(1.5);
    f->set_near_plane(0.1);
    f->set_far_plane(10);
    f->set_front_facing_only(true);
    client.push_back(m);
  }
  for (const int bits : {0, 14}) {
    auto m = test::stream_request(10 + static_cast<std::uint32_t>(bits), "tet", 0, 2, v1::ENCODING_FLOAT32);
    wire::set_final_mesh_request(bits, *m.mutable_stream_request());
    client.push_back(m);
  }
  {
    v1::ClientMessage m;
    m.mutable_cancel_stream()->set_stream_id(1);
    client.push_back(m);
    v1::ClientMessage u;
    u.mutable_update_stream_range()->set_stream_id(1);
    u.mutable_update_stream_range()->set_last_band(5);
    client.push_back(u);
    v1::ClientMessage g;
    g.mutable_get_model_info()->set_model_id("tet");
    client.push_back(g);
  }
  for (std::size_t i = 0; i < client.size(); ++i) put("fuzz_client_message", "client-" + std::to_string(i), client[i].SerializeAsString());

  server::Service& service = fuzz::fuzz_service();
  int n = 0;
  for (const char* id : {"cube", "tet"}) {
    server::ModelPtr model = service.catalog().find(id);
    v1::ServerMessage info;
    server::fill_model_info(*model, service.limits().max_band, *info.mutable_model_info());
    put("fuzz_server_message", std::string("info-") + id, info.SerializeAsString());
    for (int b = 0; b <= 3; ++b) {
      auto values = service.band(*model, model->source, b);
      fuzz::require(values.ok(), "seed band");
      for (BandEncoding e : kBandEncodings) {
        v1::ServerMessage m;
        fuzz::require(wire::fill_band(**values, e, id, "", 1, *m.mutable_band()).ok(), "seed fill_band");
        put("fuzz_server_message", "band-" + std::to_string(n), m.SerializeAsString());
        std::string header(8, '\0');
        header[0] = static_cast<char>(std::find(kBandEncodings.begin(), kBandEncodings.end(), e) - kBandEncodings.begin());
        header[1] = static_cast<char>(b);
        header[3] = static_cast<char>(n % 2);  // alternately the band's own count and an explicit one
        const auto count = static_cast<std::uint32_t>((*values)->values.size());
        std::memcpy(header.data() + 4, &count, 4);
        put("fuzz_band_decode", "band-" + std::to_string(n), header + m.band().payload());
        ++n;
      }
    }
  }
  v1::ServerMessage end;
  end.mutable_end_of_stream()->set_stream_id(1);
  end.mutable_end_of_stream()->set_bands_sent(4);
  put("fuzz_server_message", "end", end.SerializeAsString());
  put("fuzz_server_message", "error", wire::serialized_error(v1::ERROR_CODE_LIMIT, "last_band above max_band"));
}

void http_seeds() {
  const std::string auth = std::string("Authorization: Bearer ") + fuzz::kFuzzToken + "\r\n";
  const std::string cube = read(fs::path(CHIHAT_FUZZ_DATA_DIR) / "reference" / "unit-cube.off");
  const std::vector<std::string> requests = {
      "GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n",
      "GET /readyz HTTP/1.1\r\nHost: x\r\n\r\n",
      "GET /metrics HTTP/1.1\r\nHost: x\r\n\r\n",
      "GET /v1/models HTTP/1.1\r\nHost: x\r\nOrigin: https://viewer.example\r\n\r\n",
      "GET /v1/models/cube HTTP/1.1\r\nHost: x\r\n\r\n",
      "HEAD /v1/models/tet HTTP/1.1\r\nHost: x\r\n\r\n",
      "GET /v1/models/cube/bands?from=0&to=3&format=json HTTP/1.1\r\nHost: x\r\n\r\n",
      "GET /v1/models/cube/bands?from=1&to=2&encoding=quantized16 HTTP/1.1\r\nHost: x\r\nAccept: application/protobuf\r\n\r\n",
      "GET /v1/models/tet/bands?from=0&to=2&format=npy HTTP/1.1\r\nHost: x\r\nIf-None-Match: \"abc\", W/\"def\"\r\n\r\n",
      "GET /v1/models/cube/bands?from=0&to=1&selection=indices:0..4,7 HTTP/1.1\r\nHost: x\r\n\r\n",
      "GET /v1/models/cube/bands?from=0&to=1&selection=box:-1,-1,-1,2,2,0.5 HTTP/1.1\r\nHost: x\r\n\r\n",
      "GET /v1/models/cube/bands?from=0&to=0&selection=sphere:0.5,0.5,0.5,0.6 HTTP/1.1\r\nHost: x\r\n\r\n",
      "GET /v1/models/cube/bands?from=0&to=0&selection=frustum:0,0,5,0,0,-1,0,1,0,60,1,0.1,10,front=1 HTTP/1.1\r\nHost: x\r\n\r\n",
      "GET /v1/models/tet/coefficient?k=1,-2,0 HTTP/1.1\r\nHost: x\r\n\r\n",
      "GET /v1/models/cube/bands?from=%30&to=%32&content_hash=00 HTTP/1.1\r\nHost: x\r\n\r\n",
      "GET /v1/models/cube/filtered?cutoff=3&window=lanczos&format=obj HTTP/1.1\r\nHost: x\r\n\r\n",
      "GET /v1/models/%2e%2e/bands HTTP/1.1\r\nHost: x\r\n\r\n",
      "POST /v1/transfer HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: 57\r\n\r\n"
      "{\"source\":\"tet\",\"target\":\"cube\",\"from_band\":2,\"to_band\":4}",
      "PUT /v1/models/up1?mesh_format=off&name=seed HTTP/1.1\r\nHost: x\r\n" + auth + "Content-Length: " +
          std::to_string(cube.size()) + "\r\n\r\n" + cube,
      "PUT /v1/models/up2 HTTP/1.1\r\nHost: x\r\nContent-Length: 3\r\n\r\nOFF",
      "DELETE /v1/models/tet HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer wrong\r\n\r\n",
      "PATCH /v1/models/cube HTTP/1.1\r\nHost: x\r\n" + auth + "Content-Length: 2\r\n\r\n{}",
      "GET /v1/stream HTTP/1.1\r\nHost: x\r\nConnection: Upgrade\r\nUpgrade: websocket\r\nSec-WebSocket-Version: 13\r\n"
      "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Protocol: other, chihat.v1\r\nOrigin: https://viewer.example\r\n\r\n",
      "OPTIONS /v1/models HTTP/1.1\r\nHost: x\r\nOrigin: https://viewer.example\r\nAccess-Control-Request-Method: PUT\r\n\r\n",
  };
  for (std::size_t i = 0; i < requests.size(); ++i) put("fuzz_http", "request-" + std::to_string(i), requests[i]);
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::cerr << "usage: chihat_fuzz_seeds OUT_DIR\n";
    return 2;
  }
  out_dir = argv[1];
  mesh_seeds();
  message_seeds();
  http_seeds();
  std::cout << "chihat_fuzz_seeds: " << written << " seeds in " << out_dir << "\n";
  return 0;
}
