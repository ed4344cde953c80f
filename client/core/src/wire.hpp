#pragma once
// Internal to chihat::client_core: conversions between chihat.v1 messages and core types. Every
// value from the server is treated as untrusted and checked (finite, in range) before use.
// Thread safety: pure functions. Complexity: linear in the message.

#include <string>

#include "chihat/client/stream_client.hpp"
#include "chihat/v1/chihat.pb.h"

namespace chihat::client::detail {

v1::Encoding to_proto(BandEncoding encoding);
void to_proto(const Selection& selection, v1::Selection& out);
// Checks the fields stream_client.hpp's ModelSummary promises.
Result<ModelSummary> summary_from_proto(const v1::ModelInfo& info);
// [A-Za-z0-9_-]{1,64}, the server's model id rule.
bool valid_model_id(std::string_view id);
// Printable excerpt of a server-supplied string for a one-line message.
std::string excerpt(std::string_view text);

}  // namespace chihat::client::detail
