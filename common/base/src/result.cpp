#include "chihat/base/result.hpp"

namespace chihat {

// Stable lower-case identifiers: the tools and the server print them and map them to exit codes
// and HTTP statuses, so they must not change with the enumerator spelling.
const char* to_string(ErrorCode code) noexcept {
  switch (code) {
    case ErrorCode::kInvalidArgument: return "invalid_argument";
    case ErrorCode::kIo: return "io";
    case ErrorCode::kParse: return "parse";
    case ErrorCode::kLimit: return "limit";
    case ErrorCode::kInvalidMesh: return "invalid_mesh";
    case ErrorCode::kNotFound: return "not_found";
    case ErrorCode::kInternal: return "internal";
  }
  return "unknown";
}

}  // namespace chihat
