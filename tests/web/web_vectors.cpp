// web_vectors: writes the reference vectors the web viewer's JS units are tested against
// (web/test/*.test.js): band payloads in every encoding with the values the C++ codec decodes,
// payloads the C++ decoder refuses with its messages, whole chihat.v1 messages as proto/wire
// serializes them (a Band in each encoding, a frustum StreamRequest), 1D transforms by FFTW, and sampled fields
// and isosurfaces of a real solid by common/recon (FFTW's c2r). Usage: web_vectors MESH OUT_DIR
// Writes OUT_DIR/vectors.json and the fields as raw little-endian binary64 (OUT_DIR/field-*.f64).

#include <fftw3.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "chihat/bands/band_codec.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/bands/model_bands.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/recon/reconstruct.hpp"
#include "chihat/v1/chihat.pb.h"
#include "chihat/wire/band.hpp"
#include "chihat/wire/selection.hpp"

namespace {

using namespace chihat;
using json = nlohmann::json;

std::string hex(const std::string& bytes) {
  static const char* digits = "0123456789abcdef";
  std::string out;
  for (const unsigned char c : bytes) {
    out += digits[c >> 4];
    out += digits[c & 15];
  }
  return out;
}

json flat(const std::vector<std::complex<double>>& values) {
  json out = json::array();
  for (const auto& v : values) {
    out.push_back(v.real());
    out.push_back(v.imag());
  }
  return out;
}

int wire_encoding(BandEncoding e) {  // chihat.v1.Encoding
  return e == BandEncoding::kFloat64 ? 1 : e == BandEncoding::kFloat32 ? 2 : 3;
}

int fail(const std::string& message) {
  std::fprintf(stderr, "web_vectors: %s\n", message.c_str());
  return 1;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 3) return fail("usage: web_vectors MESH OUT_DIR");
  const std::filesystem::path out_dir = argv[2];
  std::filesystem::create_directories(out_dir);
  auto solid = load_solid(argv[1]);
  if (!solid) return fail(solid.error().message);
  auto frame = ModelFrame::around(bounding_box(solid->mesh));
  if (!frame) return fail(frame.error().message);
  constexpr int kTop = 10;
  auto bands = compute_bands(solid->mesh, *frame, kTop);
  if (!bands) return fail(bands.error().message);

  json doc;
  doc["mesh"] = std::filesystem::path(argv[1]).filename().string();
  doc["frame"] = {{"centre", {frame->centre().x, frame->centre().y, frame->centre().z}}, {"period", frame->period()}};
  doc["bands"] = json::array();
  for (const auto& band : bands->bands) doc["bands"].push_back(flat(band));

  // Every encoding of bands 0, 1, 5 and 10, decoded by the C++ codec.
  doc["codec"] = json::array();
  for (const int b : {0, 1, 5, 10}) {
    for (const BandEncoding e : kBandEncodings) {
      const auto& values = bands->bands[static_cast<std::size_t>(b)];
      auto payload = encode_band(values, e);
      if (!payload) return fail(payload.error().message);
      auto decoded = decode_band(*payload, e, b);
      if (!decoded) return fail(decoded.error().message);
      doc["codec"].push_back({{"band", b}, {"encoding", wire_encoding(e)}, {"name", to_string(e)},
                              {"count", values.size()}, {"payload", hex(*payload)}, {"values", flat(*decoded)}});
    }
  }
  // Payloads the C++ decoder refuses, with its message (the JS decoder words them the same).
  doc["codec_errors"] = json::array();
  auto refuse = [&](int b, BandEncoding e, std::string payload, std::size_t count) -> bool {
    auto decoded = decode_band(payload, e, count, b);
    if (decoded) return false;
    doc["codec_errors"].push_back({{"band", b}, {"encoding", wire_encoding(e)}, {"count", count},
                                   {"payload", hex(payload)}, {"message", decoded.error().message}});
    return true;
  };
  {
    const auto& values = bands->bands[1];
    std::string f32 = *encode_band(values, BandEncoding::kFloat32);
    std::string q16 = *encode_band(values, BandEncoding::kQuantized16);
    std::string f64 = *encode_band(values, BandEncoding::kFloat64);
    bool ok = refuse(1, BandEncoding::kFloat32, f32.substr(0, f32.size() - 1), values.size());
    ok = ok && refuse(1, BandEncoding::kQuantized16, q16.substr(0, q16.size() - 4), values.size());
    std::string q_min = q16;
    q_min[8] = '\x00';
    q_min[9] = '\x80';  // q_re of value 0 = -32768
    ok = ok && refuse(1, BandEncoding::kQuantized16, q_min, values.size());
    std::string nan = f64;
    for (int i = 0; i < 8; ++i) nan[static_cast<std::size_t>(16 + i)] = "\x00\x00\x00\x00\x00\x00\xf8\x7f"[i];
    ok = ok && refuse(1, BandEncoding::kFloat64, nan, values.size());
    std::string negative_scale = q16;
    negative_scale[7] = static_cast<char>(negative_scale[7] | '\x80');
    ok = ok && refuse(1, BandEncoding::kQuantized16, negative_scale, values.size());
    if (!ok) return fail("a corrupt payload was accepted by the C++ decoder");
  }

  // ServerMessage{Band} in every encoding as the server fills it (proto/wire), and the
  // ClientMessage a viewer sends for a frustum stream, with the fields it was made from.
  doc["wire_bands"] = json::array();
  for (const BandEncoding e : kBandEncodings) {
    BandValues band{5, bands->bands[5]};
    v1::ServerMessage message;
    if (auto ok = wire::fill_band(band, e, "knight-1k", "", 3, *message.mutable_band()); !ok) return fail(ok.error().message);
    auto decoded = decode_band(message.band().payload(), e, 5);
    if (!decoded) return fail(decoded.error().message);
    doc["wire_bands"].push_back({{"encoding", wire_encoding(e)}, {"message", hex(message.SerializeAsString())},
                                 {"values", flat(*decoded)}, {"scale", message.band().scale()}});
  }
  {
    FrustumSelection f;
    f.eye = {0.25, -1.5, 3.75};
    f.direction = {-0.1, 0.4, -0.9};
    f.up = {0.25, 1, 0.5};  // every field non-zero: protobufjs writes a 0 it was given, C++ omits it
    f.fov_y_degrees = 45;
    f.aspect = 1.5;
    f.near = 0.125;
    f.far = 9.5;
    v1::ClientMessage message;
    v1::StreamRequest& request = *message.mutable_stream_request();
    request.set_stream_id(7);
    request.set_model_id("knight-1k");
    request.set_first_band(2);  // non-zero, as every field here (see up below)
    request.set_last_band(12);
    request.set_encoding(v1::ENCODING_QUANTIZED16);
    wire::to_proto(Selection::frustum(f), *request.mutable_selection());
    const auto v = [](Vec3 p) { return json{{"x", p.x}, {"y", p.y}, {"z", p.z}}; };
    doc["wire_request"] = {
        {"message", hex(message.SerializeAsString())},
        {"fields", {{"streamId", 7}, {"modelId", "knight-1k"}, {"firstBand", 2}, {"lastBand", 12}, {"encoding", 3},
                    {"selection", {{"frustum", {{"eye", v(f.eye)}, {"direction", v(f.direction)}, {"up", v(f.up)},
                                                {"verticalFovDegrees", f.fov_y_degrees}, {"aspect", f.aspect},
                                                {"nearPlane", f.near}, {"farPlane", f.far}}}}}}}};
  }

  // FFTW's backward 1D transform (exp(+2πi jk/n), unnormalized) of random data.
  doc["fft"] = json::array();
  std::mt19937_64 random(20);
  std::uniform_real_distribution<double> unit(-1, 1);
  for (const int n : {2, 3, 5, 8, 30, 48, 60, 72, 150, 270}) {
    std::vector<fftw_complex> in(static_cast<std::size_t>(n)), out(static_cast<std::size_t>(n));
    json input = json::array(), output = json::array();
    for (auto& v : in) {
      v[0] = unit(random);
      v[1] = unit(random);
      input.push_back(v[0]);
      input.push_back(v[1]);
    }
    fftw_plan plan = fftw_plan_dft_1d(n, in.data(), out.data(), FFTW_BACKWARD, FFTW_ESTIMATE);
    fftw_execute(plan);
    fftw_destroy_plan(plan);
    for (const auto& v : out) {
      output.push_back(v[0]);
      output.push_back(v[1]);
    }
    doc["fft"].push_back({{"n", n}, {"input", input}, {"output", output}});
  }

  // Fields and isosurfaces by common/recon.
  doc["recon"] = json::array();
  struct Case {
    int band;
    Window window;
    int grid;
  };
  for (const Case c : {Case{6, Window::kLanczos, 0}, Case{10, Window::kLanczos, 0}, Case{8, Window::kNone, 36},
                       Case{10, Window::kGaussian, 0}}) {
    ReconstructOptions options;
    options.band = c.band;
    options.window = c.window;
    options.grid = c.grid;
    FieldTimings timings;
    auto field = sample_indicator(*bands, options, &timings);
    if (!field) return fail(field.error().message);
    const std::string name = "field-" + std::to_string(c.band) + "-" + to_string(c.window) + ".f64";
    std::ofstream(out_dir / name, std::ios::binary)
        .write(reinterpret_cast<const char*>(field->data()), static_cast<std::streamsize>(field->size() * sizeof(double)));
    const TriangleMesh mesh = extract_isosurface(*field);
    json first = json::array();
    for (std::size_t i = 0; i < std::min<std::size_t>(mesh.vertices.size(), 16); ++i) {
      first.push_back({mesh.vertices[i].x, mesh.vertices[i].y, mesh.vertices[i].z});
    }
    json normals = json::array();
    const std::vector<Vec3> field_normal = field_normals(*field, mesh);
    for (std::size_t i = 0; i < std::min<std::size_t>(field_normal.size(), 64); ++i) {
      normals.push_back({field_normal[i].x, field_normal[i].y, field_normal[i].z});
    }
    json tri = json::array();
    for (std::size_t i = 0; i < std::min<std::size_t>(mesh.triangles.size(), 16); ++i) {
      tri.push_back({mesh.triangles[i][0], mesh.triangles[i][1], mesh.triangles[i][2]});
    }
    doc["recon"].push_back({{"band", c.band}, {"window", to_string(c.window)}, {"grid", field->n()},
                            {"field", name}, {"vertices", mesh.vertices.size()}, {"triangles", mesh.triangles.size()},
                            {"first_vertices", first}, {"first_triangles", tri}, {"first_normals", normals},
                            {"seconds", timings.window_seconds + timings.fft_seconds}});
  }
  std::ofstream(out_dir / "vectors.json") << doc.dump();
  std::printf("web_vectors: %s/vectors.json\n", out_dir.string().c_str());
  return 0;
}
