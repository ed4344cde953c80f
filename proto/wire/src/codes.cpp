#include "chihat/wire/codes.hpp"

namespace chihat::wire {

Result<BandEncoding> encoding_from_proto(int encoding) {
  switch (encoding) {
    case v1::ENCODING_UNSPECIFIED:
    case v1::ENCODING_FLOAT32:
      return BandEncoding::kFloat32;
    case v1::ENCODING_FLOAT64:
      return BandEncoding::kFloat64;
    case v1::ENCODING_QUANTIZED16:
      return BandEncoding::kQuantized16;
    default:
      return make_error(ErrorCode::kInvalidArgument, "unsupported encoding " + std::to_string(encoding));
  }
}

v1::Encoding to_proto(BandEncoding encoding) {
  switch (encoding) {
    case BandEncoding::kFloat64:
      return v1::ENCODING_FLOAT64;
    case BandEncoding::kFloat32:
      return v1::ENCODING_FLOAT32;
    case BandEncoding::kQuantized16:
      return v1::ENCODING_QUANTIZED16;
  }
  return v1::ENCODING_FLOAT32;
}

v1::ErrorCode to_proto(ErrorCode code) {
  switch (code) {
    case ErrorCode::kInvalidArgument:
      return v1::ERROR_CODE_INVALID_ARGUMENT;
    case ErrorCode::kIo:
      return v1::ERROR_CODE_IO;
    case ErrorCode::kParse:
      return v1::ERROR_CODE_PARSE;
    case ErrorCode::kLimit:
      return v1::ERROR_CODE_LIMIT;
    case ErrorCode::kInvalidMesh:
      return v1::ERROR_CODE_INVALID_MESH;
    case ErrorCode::kNotFound:
      return v1::ERROR_CODE_NOT_FOUND;
    case ErrorCode::kInternal:
      return v1::ERROR_CODE_INTERNAL;
  }
  return v1::ERROR_CODE_INTERNAL;
}

std::string serialized_error(v1::ErrorCode code, std::string_view message, const std::uint32_t* stream_id) {
  v1::ServerMessage m;
  auto* e = m.mutable_error();
  e->set_code(code);
  e->set_message(std::string(message));
  if (stream_id) e->set_stream_id(*stream_id);
  return m.SerializeAsString();
}

}  // namespace chihat::wire
