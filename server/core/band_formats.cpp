#include "core/band_formats.hpp"

#include <bit>
#include <cstdint>

#include <nlohmann/json.hpp>

#include "chihat/bands/bands.hpp"
#include "chihat/base/byte_io.hpp"
#include "chihat/v1/chihat.pb.h"
#include "chihat/wire/band.hpp"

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
  v1::BandList list;
  for (const BandPtr& band : set.bands) {
    auto filled = wire::fill_band(*band, set.encoding, set.model_id, set.selection_hash, 0, *list.add_bands());
    if (!filled) return filled.error();
  }
  return list.SerializeAsString();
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
      put_le(out, static_cast<std::int32_t>(band->band));
      for (const int component : ks[i]) put_le(out, static_cast<std::int32_t>(component));
      if (set.encoding == BandEncoding::kFloat32) {
        // Exact: float32 decoded values are floats widened to double.
        put_le(out, std::bit_cast<std::uint32_t>(static_cast<float>((*values)[i].real())));
        put_le(out, std::bit_cast<std::uint32_t>(static_cast<float>((*values)[i].imag())));
      } else {
        put_le(out, (*values)[i].real());
        put_le(out, (*values)[i].imag());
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
  put_le(out, static_cast<std::uint16_t>(dict.size()));  // a header below 64 KiB by construction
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
