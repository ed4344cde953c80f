// libFuzzer harness for what the WebSocket session does with one binary frame
// (server/net/websocket_session.cpp): parse a ClientMessage; for a StreamRequest, the checks of
// open_stream in the same order (model, band range against max_band, encoding, selection from
// the proto, validate), then resolve the selection against the model and compute, encode and
// decode the first band as the stream would. Properties: a selection that validates prints a
// canonical text that parses back (query form) to the same canonical text, and a band the
// server would send decodes to the values it computed.
#include <cstddef>
#include <cstdint>
#include <string>

#include "chihat/bands/band_codec.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/mesh/selection.hpp"
#include "chihat/v1/chihat.pb.h"
#include "chihat/wire/wire.hpp"
#include "core/model_wire.hpp"
#include "fuzz_support.hpp"

using namespace chihat;
using namespace chihat::server;

namespace {

void stream_request(Service& service, const v1::StreamRequest& request) {
  const ServerLimits& limits = service.limits();
  ModelPtr model = service.catalog().find(request.model_id());
  if (!model) return;
  if (request.first_band() > request.last_band()) return;
  if (request.last_band() > static_cast<std::uint32_t>(limits.max_band)) return;
  auto encoding = wire::encoding_from_proto(request.encoding());
  if (!encoding) return;
  auto selection = wire::selection_from_proto(request.selection());
  if (!selection) {
    fuzz::require(!selection.error().message.empty(), "selection_from_proto: empty error");
    return;
  }
  SelectionOptions options;
  options.max_indices = limits.max_selection_items;
  if (auto valid = validate(*selection, options); !valid) return;
  const std::string text = canonical_text(*selection);
  auto reparsed = parse_selection_text(text, limits.max_selection_items);
  fuzz::require(reparsed.ok(), "canonical text does not parse: '" + text.substr(0, 200) + "': " +
                                   (reparsed ? "" : reparsed.error().message));
  fuzz::require(canonical_text(*reparsed) == text, "canonical text changes on reparse: '" + text.substr(0, 200) + "'");
  fuzz::require(selection_hash(*reparsed) == selection_hash(*selection), "selection hash changes on reparse");
  auto resolved = resolve_selection(*model, *selection, limits.max_selection_items);
  if (!resolved) return;
  fuzz::require(resolved->triangles <= model->stats.triangles, "selection larger than the model");
  if (resolved->triangles == 0) return;
  const int b = static_cast<int>(request.first_band());
  auto band = service.band(*model, resolved->source, b);
  if (!band) return;
  v1::Band wire;
  auto filled = wire::fill_band(**band, *encoding, model->id, resolved->wire_selection_hash, request.stream_id(), wire);
  if (!filled) return;
  v1::ServerMessage envelope;
  *envelope.mutable_band() = wire;
  v1::ServerMessage received;
  fuzz::require(received.ParseFromString(envelope.SerializeAsString()), "a Band the server sends does not parse");
  auto decoded = decode_band(received.band().payload(), *encoding, b);
  fuzz::require(decoded.ok(), "a Band the server sends does not decode: " + (decoded ? "" : decoded.error().message));
  fuzz::require(decoded->size() == band_size(b), "decoded band has the wrong size");
  if (*encoding == BandEncoding::kFloat64) {
    fuzz::require(*decoded == (*band)->values, "float64 band changed on the wire");
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  Service& service = fuzz::fuzz_service();
  v1::ClientMessage message;
  if (!message.ParseFromArray(data, static_cast<int>(size))) return 0;
  switch (message.kind_case()) {
    case v1::ClientMessage::kStreamRequest:
      stream_request(service, message.stream_request());
      break;
    case v1::ClientMessage::kGetModelInfo:
      if (ModelPtr model = service.catalog().find(message.get_model_info().model_id())) {
        v1::ServerMessage info;
        fill_model_info(*model, service.limits().max_band, *info.mutable_model_info());
        fuzz::require(!info.SerializeAsString().empty(), "empty ModelInfo");
      }
      break;
    case v1::ClientMessage::kCancelStream:
    case v1::ClientMessage::kUpdateStreamRange:
    case v1::ClientMessage::KIND_NOT_SET:
      break;  // plain integers: the session compares them with its own state only
  }
  return 0;
}
