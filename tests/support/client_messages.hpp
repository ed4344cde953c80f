#pragma once
// chihat.v1 ClientMessages that tests, the stream-protocol tests and the fuzz seed writer build,
// written once. Socket-free (protobuf only), so core tests and fuzzers include it without Beast.
// Thread safety: pure functions. Complexity: O(1).

#include <cstdint>
#include <string>

#include "chihat/v1/chihat.pb.h"

namespace chihat::test {

// A StreamRequest for model bands first..last (rate 0: the server's default rate; encoding
// ENCODING_UNSPECIFIED is float32). Fields left at their proto3 defaults are not serialized.
inline v1::ClientMessage stream_request(std::uint32_t id, const std::string& model, std::uint32_t first,
                                        std::uint32_t last, v1::Encoding encoding = v1::ENCODING_FLOAT64,
                                        std::uint64_t rate = 0) {
  v1::ClientMessage m;
  auto* r = m.mutable_stream_request();
  r->set_stream_id(id);
  r->set_model_id(model);
  r->set_first_band(first);
  r->set_last_band(last);
  r->set_encoding(encoding);
  r->set_max_bytes_per_second(rate);
  return m;
}

}  // namespace chihat::test
