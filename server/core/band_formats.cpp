#include "core/band_formats.hpp"

#include <cstdint>
#include <cstring>

#include <google/protobuf/io/coded_stream.h>
#include <google/protobuf/io/zero_copy_stream_impl_lite.h>
#include <nlohmann/json.hpp>

#include "chihat/bands/bands.hpp"
#include "core/wire.hpp"

namespace chihat::server {

const char* to_string(BandFormat format) noexcept {
  switch (format) {
    case BandFormat::kJson:
      return "json";
    case BandFormat::kProtobuf:
      return "protobuf";
    case BandFormat::kNpy:
      return "npy";
  }
  return "json";
}

const char* content_type(BandFormat format) noexcept {
  switch (format) {
    case BandFormat::kJson:
      return "application/json";
    case BandFormat::kProtobuf:
      return "application/protobuf";
    case BandFormat::kNpy:
      return "application/x-npy";
  }
  return "application/json";
}

namespace {

// The values a client of `encoding` decodes, so every format shows the same numbers.
Result<std::vector<std::complex<double>>> wire_values(const BandValues& band, BandEncoding encoding) {
  if (encoding == BandEncoding::kFloat64) return band.values;
  auto payload = encode_band(band.values, encoding);
  if (!payload) return payload.error();
  return decode_band(*payload, encoding, band.values.size(), band.band);
}

Result<std::string> render_protobuf(const BandSet& set) {
  std::string out;
  {
    google::protobuf::io::StringOutputStream raw(&out);
    google::protobuf::io::CodedOutputStream coded(&raw);
    for (const BandPtr& band : set.bands) {
      v1::Band message;
      auto filled = fill_band(*band, set.encoding, set.model_id, set.selection_hash, 0, message);
      if (!filled) return filled.error();
      // Field 1, wire type 2 (length-delimited): what `repeated Band bands = 1` serializes to.
      coded.WriteTag((1u << 3) | 2u);
      coded.WriteVarint64(message.ByteSizeLong());
      message.SerializeWithCachedSizes(&coded);
    }
  }
  return out;
}

Result<std::string> render_json(const BandSet& set) {
  nlohmann::json doc;
  doc["model_id"] = set.model_id;
  doc["selection_hash"] = set.selection_hash;
  doc["encoding"] = to_string(set.encoding);
  doc["from"] = set.from;
  doc["to"] = set.to;
  nlohmann::json bands = nlohmann::json::array();
  for (const BandPtr& band : set.bands) {
    auto values = wire_values(*band, set.encoding);
    if (!values) return values.error();
    const std::vector<Wavenumber> ks = band_wavenumbers(band->band);
    nlohmann::json entries = nlohmann::json::array();
    for (std::size_t i = 0; i < ks.size() && i < values->size(); ++i) {
      entries.push_back({{"k", {ks[i][0], ks[i][1], ks[i][2]}}, {"re", (*values)[i].real()}, {"im", (*values)[i].imag()}});
    }
    nlohmann::json b;
    b["band"] = band->band;
    b["count"] = band->values.size();
    b["scale"] = set.encoding == BandEncoding::kQuantized16 ? quantized16_scale(band->values) : 0.0;
    b["values"] = std::move(entries);
    bands.push_back(std::move(b));
  }
  doc["bands"] = std::move(bands);
  return doc.dump();
}

void put_le32(std::string& out, std::uint32_t v) {
  for (int i = 0; i < 4; ++i) out.push_back(static_cast<char>((v >> (8 * i)) & 0xFF));
}

void put_le_double(std::string& out, double v) {
  std::uint64_t bits;
  std::memcpy(&bits, &v, sizeof bits);
  for (int i = 0; i < 8; ++i) out.push_back(static_cast<char>((bits >> (8 * i)) & 0xFF));
}

void put_le_float(std::string& out, float v) {
  std::uint32_t bits;
  std::memcpy(&bits, &v, sizeof bits);
  put_le32(out, bits);
}

Result<std::string> render_npy(const BandSet& set) {
  std::size_t rows = 0;
  for (const BandPtr& band : set.bands) rows += band->values.size();
  std::string out = npy_header(rows, set.encoding);
  const std::size_t value_bytes = set.encoding == BandEncoding::kFloat32 ? 8 : 16;
  out.reserve(out.size() + rows * (16 + value_bytes));
  for (const BandPtr& band : set.bands) {
    auto values = wire_values(*band, set.encoding);
    if (!values) return values.error();
    const std::vector<Wavenumber> ks = band_wavenumbers(band->band);
    for (std::size_t i = 0; i < ks.size() && i < values->size(); ++i) {
      put_le32(out, static_cast<std::uint32_t>(band->band));
      for (int c = 0; c < 3; ++c) put_le32(out, static_cast<std::uint32_t>(ks[i][static_cast<std::size_t>(c)]));
      if (set.encoding == BandEncoding::kFloat32) {
        // Exact: float32 decoded values are floats widened to double.
        put_le_float(out, static_cast<float>((*values)[i].real()));
        put_le_float(out, static_cast<float>((*values)[i].imag()));
      } else {
        put_le_double(out, (*values)[i].real());
        put_le_double(out, (*values)[i].imag());
      }
    }
  }
  return out;
}

}  // namespace

std::string npy_header(std::size_t rows, BandEncoding encoding) {
  std::string dict = "{'descr': [('band', '<i4'), ('k', '<i4', (3,)), ('c', '";
  dict += encoding == BandEncoding::kFloat32 ? "<c8" : "<c16";
  dict += "')], 'fortran_order': False, 'shape': (" + std::to_string(rows) + ",), }";
  // Magic (6) + version (2) + header length (2) + dict + padding + '\n', a multiple of 64.
  const std::size_t unpadded = 10 + dict.size() + 1;
  dict.append((64 - unpadded % 64) % 64, ' ');
  dict.push_back('\n');
  std::string out("\x93NUMPY\x01\x00", 8);
  out.push_back(static_cast<char>(dict.size() & 0xFF));
  out.push_back(static_cast<char>((dict.size() >> 8) & 0xFF));
  out += dict;
  return out;
}

Result<std::string> render_bands(const BandSet& set, BandFormat format) {
  switch (format) {
    case BandFormat::kJson:
      return render_json(set);
    case BandFormat::kProtobuf:
      return render_protobuf(set);
    case BandFormat::kNpy:
      return render_npy(set);
  }
  return render_json(set);
}

}  // namespace chihat::server
