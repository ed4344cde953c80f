// StreamClient's request state machine (stream_client_impl.hpp): what the network thread does
// with each server message. Every message is checked before anything of it is used (the server
// is not trusted, stream_client.hpp); a violation ends the request with kProtocol and drops the
// connection, because nothing later on it could be trusted either.

#include <algorithm>
#include <chrono>
#include <memory>
#include <string>

#include "chihat/bands/bands.hpp"
#include "chihat/wire/wire.hpp"
#include "stream_client_impl.hpp"

namespace chihat::client {

namespace {

const char* server_code_name(int code) {
  return v1::ErrorCode_IsValid(code) ? v1::ErrorCode_Name(static_cast<v1::ErrorCode>(code)).c_str() : "unknown code";
}

}  // namespace

void StreamClient::Impl::set_state(StreamState state, std::string message) {
  update(active.gen, ClientEvent::Kind::kState, -1, [&] {
    snap.state = state;
    snap.message = std::move(message);
  });
}

void StreamClient::Impl::fail(FailureKind kind, std::string message, bool drop) {
  update(active.gen, ClientEvent::Kind::kState, -1, [&] {
    snap.state = StreamState::kFailed;
    snap.failure = kind;
    snap.message = std::move(message);
  });
  if (drop) {
    drop_connection();
  } else if (active.phase == Phase::kStreaming && conn && conn->open && active.stream_id != 0) {
    send_cancel(active.stream_id);
  }
  backoff.cancel();
  active.phase = Phase::kNone;
  active.stream_id = 0;
}

void StreamClient::Impl::protocol_error(const std::string& what) {
  fail(FailureKind::kProtocol, "protocol error from " + options.url.text() + ": " + what, true);
}

void StreamClient::Impl::start(std::uint64_t gen, StreamRequestOptions req) {
  {
    std::lock_guard lock(m);
    if (snap.generation != gen || stream_detail::terminal(snap.state)) return;  // superseded or cancelled already
  }
  end_active();
  active = Active{};
  active.gen = gen;
  active.req = std::move(req);
  active.next_band = active.req.bands.first;
  if (conn && conn->open) {
    active.ever_connected = true;
    ask_info();
  } else {
    connect();
  }
}

void StreamClient::Impl::end_active() {
  if (active.phase == Phase::kStreaming && conn && conn->open && active.stream_id != 0) send_cancel(active.stream_id);
  backoff.cancel();
  active.phase = Phase::kNone;
  active.stream_id = 0;
}

void StreamClient::Impl::on_connected() {
  if (active.phase != Phase::kConnecting) return;  // cancelled meanwhile: stay connected, idle
  active.ever_connected = true;
  ask_info();
}

void StreamClient::Impl::ask_info() {
  active.phase = Phase::kAwaitInfo;
  v1::ClientMessage msg;
  msg.mutable_get_model_info()->set_model_id(active.req.model_id);
  send(msg.SerializeAsString());
}

void StreamClient::Impl::on_message(const std::string& bytes, bool text) {
  if (active.phase != Phase::kNone) {
    std::lock_guard lock(m);
    if (snap.generation == active.gen) snap.bytes_received += bytes.size();
  }
  if (text) return protocol_error("a text frame of " + std::to_string(bytes.size()) + " bytes");
  v1::ServerMessage msg;
  if (!msg.ParseFromString(bytes)) {
    return protocol_error("a frame of " + std::to_string(bytes.size()) +
                          " bytes that does not parse as chihat.v1.ServerMessage");
  }
  switch (msg.kind_case()) {
    case v1::ServerMessage::kModelInfo: return on_info(msg.model_info());
    case v1::ServerMessage::kBand: return on_band(msg.band());
    case v1::ServerMessage::kEndOfStream: return on_end(msg.end_of_stream());
    case v1::ServerMessage::kError: return on_error(msg.error());
    case v1::ServerMessage::kFinalMesh: return on_final_mesh(msg.final_mesh());
    case v1::ServerMessage::KIND_NOT_SET:
      return;  // a newer message kind (proto/README.md: v1 peers ignore what they do not know)
  }
}

void StreamClient::Impl::on_info(const v1::ModelInfo& info) {
  if (active.phase != Phase::kAwaitInfo && active.phase != Phase::kStreaming) return;
  if (info.id() != active.req.model_id) return;  // an old stream's, of another model
  auto summary = wire::summary_from_proto(info);
  if (!summary) return protocol_error(summary.error().message);
  if (active.have_info && summary->content_hash != active.content_hash) {
    return fail(FailureKind::kBroken,
                "model '" + active.req.model_id + "' changed on the server (content hash " + active.content_hash +
                    " -> " + summary->content_hash + "); the bands received cannot be continued",
                false);
  }
  if (active.phase == Phase::kStreaming) return;  // the stream's own copy: checked above
  auto model_frame = ModelFrame::from(summary->frame_centre, summary->frame_period);
  if (!model_frame) return protocol_error("model info: " + model_frame.error().message);
  const bool resume = active.have_info;
  if (!resume) {
    const auto& r = active.req.bands;
    const int last = r.last < 0 ? summary->max_band : r.last;
    if (last > summary->max_band) {
      return fail(FailureKind::kInvalidArgument,
                  "bands " + std::to_string(r.first) + ":" + std::to_string(last) + ": model '" + summary->id +
                      "' is served up to band " + std::to_string(summary->max_band),
                  false);
    }
    if (r.first > last) {
      return fail(FailureKind::kInvalidArgument,
                  "bands " + std::to_string(r.first) + ": above the model's max band " +
                      std::to_string(summary->max_band),
                  false);
    }
    active.last = last;
    active.content_hash = summary->content_hash;
    active.have_info = true;
  }
  const bool applied = update(active.gen, ClientEvent::Kind::kModelInfo, -1, [&] {
    snap.model = *summary;
    snap.bands = {active.req.bands.first, active.last};
    if (resume) ++snap.reconnects;
    if (bands.size() != static_cast<std::size_t>(active.last) + 1) bands.assign(static_cast<std::size_t>(active.last) + 1, {});
    frame = *model_frame;
  });
  if (!applied) return;
  // Everything arrived before the break (a final mesh still missing is asked for again).
  if (active.next_band > active.last && !wants_final_mesh()) return complete();
  open_stream();
}

void StreamClient::Impl::open_stream() {
  v1::ClientMessage msg;
  auto* r = msg.mutable_stream_request();
  active.stream_id = ++conn->last_issued;
  r->set_stream_id(active.stream_id);
  r->set_model_id(active.req.model_id);
  // Only a missing final mesh is left after a break: the last band once more, then the mesh.
  active.repeat_last_band = active.next_band > active.last;
  r->set_first_band(static_cast<std::uint32_t>(std::min(active.next_band, active.last)));
  r->set_last_band(static_cast<std::uint32_t>(active.last));
  if (!active.req.selection.is_all()) wire::to_proto(active.req.selection, *r->mutable_selection());
  r->set_encoding(wire::to_proto(active.req.encoding));
  r->set_max_bytes_per_second(active.req.max_bytes_per_second);
  r->set_tolerance(active.req.tolerance);
  wire::set_final_mesh_request(active.req.final_mesh_bits, *r);
  active.phase = Phase::kStreaming;
  send(msg.SerializeAsString());
  set_state(StreamState::kStreaming, "streaming bands " + std::to_string(active.next_band) + ".." +
                                         std::to_string(active.last) + " of '" + active.req.model_id + "'");
}

void StreamClient::Impl::on_band(const v1::Band& band) {
  const std::uint32_t id = band.stream_id();
  if (active.phase != Phase::kStreaming || id != active.stream_id) {
    if (issued(id)) return;  // a cancelled stream's band still in flight
    return protocol_error("a band for stream " + std::to_string(id) + ", which this client never opened");
  }
  const int b = static_cast<int>(std::min<std::uint32_t>(band.band(), kMaxSupportedBand + 1));
  const std::string name = "band " + std::to_string(band.band());
  if (band.model_id() != active.req.model_id) {
    return protocol_error(name + ": model '" + wire::printable_excerpt(band.model_id()) + "', requested '" +
                          active.req.model_id + "'");
  }
  if (active.repeat_last_band && b == active.last) {
    active.repeat_last_band = false;  // held already: the resume asked for it only to get the final mesh
    return;
  }
  if (b != active.next_band) {
    return protocol_error(name + " out of order: expected band " + std::to_string(active.next_band));
  }
  if (b > active.last) return protocol_error(name + " beyond the requested last band " + std::to_string(active.last));
  const auto wire_encoding = wire::encoding_from_proto(band.encoding());
  if (!wire_encoding) return protocol_error(name + ": unknown encoding " + std::to_string(band.encoding()));
  const BandEncoding encoding = *wire_encoding;
  if (encoding != active.req.encoding) {
    return protocol_error(name + ": encoding " + to_string(encoding) + ", requested " + to_string(active.req.encoding));
  }
  const std::size_t expected = band_size(b);
  if (band.count() != expected) {
    return protocol_error(name + ": count " + std::to_string(band.count()) + ", expected " + std::to_string(expected));
  }
  if (active.have_selection_hash && band.selection_hash() != active.selection_hash) {
    return protocol_error(name + ": selection hash changed within the request");
  }
  auto values = decode_band(band.payload(), encoding, expected, b);
  if (!values) return protocol_error(values.error().message);
  if (encoding == BandEncoding::kQuantized16) {
    auto scale = read_quantized16_scale(band.payload(), b);
    if (!scale) return protocol_error(scale.error().message);
    if (*scale != band.scale()) return protocol_error(name + ": scale field differs from the payload's header");
  }
  active.selection_hash = band.selection_hash();
  active.have_selection_hash = true;
  ++active.next_band;
  const std::size_t payload = band.payload().size();
  update(active.gen, ClientEvent::Kind::kBand, b, [&] {
    bands[static_cast<std::size_t>(b)] = std::move(*values);
    snap.complete_band = b;
    snap.coefficients += expected;
    snap.payload_bytes += payload;
    snap.selection_hash = wire::printable_excerpt(band.selection_hash());
    if (!snap.first_band_seconds) {
      snap.first_band_seconds = std::chrono::duration<double>(Clock::now() - started_at).count();
    }
    snap.message = "received band " + std::to_string(b) + " of " + std::to_string(active.last);
  });
}

void StreamClient::Impl::on_final_mesh(const v1::FinalMesh& message) {
  const std::uint32_t id = message.stream_id();
  if (active.phase != Phase::kStreaming || id != active.stream_id) {
    if (issued(id)) return;  // a cancelled stream's
    return protocol_error("a final mesh for stream " + std::to_string(id) + ", which this client never opened");
  }
  if (!active.req.final_mesh_bits) return protocol_error("a final mesh, which this stream did not ask for");
  if (active.have_final_mesh) return protocol_error("a second final mesh");
  if (active.next_band <= active.last || active.repeat_last_band) {
    return protocol_error("the final mesh before band " + std::to_string(std::min(active.next_band, active.last)));
  }
  if (message.model_id() != active.req.model_id) {
    return protocol_error("final mesh: model '" + wire::printable_excerpt(message.model_id()) + "', requested '" +
                          active.req.model_id + "'");
  }
  if (message.selection_hash() != active.selection_hash) {
    return protocol_error("final mesh: selection hash differs from the bands'");
  }
  std::size_t model_triangles = 0;
  {
    std::lock_guard lock(m);
    if (snap.model) model_triangles = static_cast<std::size_t>(snap.model->triangles);
  }
  // The model's counts bound what decoding may allocate; the whole model is exactly its triangles.
  MeshLimits limits;
  limits.max_triangles = model_triangles;
  limits.max_vertices = 3 * model_triangles;
  limits.max_file_bytes = options.max_message_bytes;
  const auto start = Clock::now();
  auto mesh = wire::final_mesh_from_proto(message, *active.req.final_mesh_bits, limits);
  if (!mesh) return protocol_error(mesh.error().message);
  const double seconds = std::chrono::duration<double>(Clock::now() - start).count();
  if (message.selection_hash().empty() && mesh->triangles.size() != model_triangles) {
    return protocol_error("final mesh: " + std::to_string(mesh->triangles.size()) + " triangles, the model has " +
                          std::to_string(model_triangles));
  }
  active.have_final_mesh = true;
  FinalMeshInfo info{mesh->triangles.size(), mesh->vertices.size(), message.draco().size(),
                     static_cast<int>(message.position_bits()), seconds};
  auto shared = std::make_shared<const TriangleMesh>(std::move(*mesh));
  update(active.gen, ClientEvent::Kind::kFinalMesh, active.last, [&] {
    final_mesh = std::move(shared);
    snap.final_mesh = info;
    snap.message = "received the final mesh: " + std::to_string(info.triangles) + " triangles";
  });
}

void StreamClient::Impl::complete() {
  active.phase = Phase::kNone;
  active.stream_id = 0;
  update(active.gen, ClientEvent::Kind::kState, -1, [&] {
    snap.state = StreamState::kComplete;
    snap.message = "complete: bands " + std::to_string(snap.bands.first) + ".." + std::to_string(snap.bands.last) +
                   ", " + std::to_string(snap.coefficients) + " coefficients" +
                   (snap.final_mesh ? ", final mesh of " + std::to_string(snap.final_mesh->triangles) + " triangles" : "");
  });
}

void StreamClient::Impl::on_end(const v1::EndOfStream& end) {
  const std::uint32_t id = end.stream_id();
  if (active.phase != Phase::kStreaming || id != active.stream_id) {
    if (issued(id)) return;
    return protocol_error("end of stream " + std::to_string(id) + ", which this client never opened");
  }
  if (end.cancelled()) {
    return fail(FailureKind::kRefused, "the server cancelled the stream after band " + std::to_string(active.next_band - 1),
                false);
  }
  if (active.next_band <= active.last) {
    return protocol_error("the stream ended before band " + std::to_string(active.next_band) + " (requested up to " +
                          std::to_string(active.last) + ")");
  }
  if (wants_final_mesh()) return protocol_error("the stream ended without the final mesh it asked for");
  complete();
}

void StreamClient::Impl::on_error(const v1::Error& error) {
  const std::string text = std::string(server_code_name(error.code())) + ": " + wire::printable_excerpt(error.message());
  if (error.has_stream_id()) {
    const std::uint32_t id = error.stream_id();
    if (active.phase != Phase::kStreaming || id != active.stream_id) {
      if (issued(id)) return;
      return protocol_error("an error for stream " + std::to_string(id) + ", which this client never opened (" + text + ")");
    }
  } else if (active.phase != Phase::kAwaitInfo && active.phase != Phase::kStreaming) {
    return;  // about nothing this client is waiting for
  }
  if (error.code() == v1::ERROR_CODE_NOT_FOUND) {
    return fail(FailureKind::kNotFound,
                "model '" + active.req.model_id + "' not found on " + options.url.text() + " (" + text + ")", false);
  }
  fail(FailureKind::kRefused, "server error from " + options.url.text() + ": " + text, false);
}

}  // namespace chihat::client
