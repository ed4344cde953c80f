#include <gtest/gtest.h>

#include <complex>
#include <string>
#include <vector>

#include "chihat/bands/band_codec.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/v1/chihat.pb.h"

namespace chihat {
namespace {

TEST(Proto, BandServerMessageRoundTrip) {
  const int b = 5;
  std::vector<std::complex<double>> values(band_size(b));
  for (std::size_t i = 0; i < values.size(); ++i) values[i] = {0.01 * double(i), -0.02 * double(i)};
  auto payload = encode_band(values, BandEncoding::kQuantized16);
  ASSERT_TRUE(payload.ok());
  auto scale = read_quantized16_scale(*payload, b);
  ASSERT_TRUE(scale.ok());

  v1::ServerMessage out;
  v1::Band* band = out.mutable_band();
  band->set_stream_id(42);
  band->set_model_id("m-0123");
  band->set_selection_hash("ab12");
  band->set_band(b);
  band->set_encoding(v1::ENCODING_QUANTIZED16);
  band->set_count(static_cast<std::uint32_t>(values.size()));
  band->set_payload(*payload);
  band->set_scale(*scale);
  std::string wire;
  ASSERT_TRUE(out.SerializeToString(&wire));

  v1::ServerMessage in;
  ASSERT_TRUE(in.ParseFromString(wire));
  ASSERT_EQ(in.kind_case(), v1::ServerMessage::kBand);
  const v1::Band& got = in.band();
  EXPECT_EQ(got.stream_id(), 42u);
  EXPECT_EQ(got.model_id(), "m-0123");
  EXPECT_EQ(got.selection_hash(), "ab12");
  EXPECT_EQ(got.band(), static_cast<std::uint32_t>(b));
  EXPECT_EQ(got.encoding(), v1::ENCODING_QUANTIZED16);
  EXPECT_EQ(got.count(), values.size());
  EXPECT_EQ(got.payload(), *payload);
  EXPECT_EQ(got.scale(), *scale);
  auto decoded =
      decode_band(got.payload(), BandEncoding::kQuantized16, got.count(), int(got.band()));
  ASSERT_TRUE(decoded.ok()) << decoded.error().message;
  EXPECT_EQ(decoded->size(), values.size());
}

TEST(Proto, ClientMessageRoundTripKeepsOneofAndPresence) {
  v1::ClientMessage out;
  v1::StreamRequest* r = out.mutable_stream_request();
  r->set_stream_id(7);
  r->set_model_id("m");
  r->set_first_band(0);
  r->set_last_band(32);
  v1::Frustum* f = r->mutable_selection()->mutable_frustum();
  f->mutable_eye()->set_z(5);
  f->mutable_direction()->set_z(-1);
  f->mutable_up()->set_y(1);
  f->set_vertical_fov_degrees(45);
  f->set_aspect(1.5);
  f->set_near_plane(0.1);
  f->set_far_plane(100);
  f->set_front_facing_only(true);
  std::string wire;
  ASSERT_TRUE(out.SerializeToString(&wire));
  v1::ClientMessage in;
  ASSERT_TRUE(in.ParseFromString(wire));
  ASSERT_EQ(in.kind_case(), v1::ClientMessage::kStreamRequest);
  EXPECT_EQ(in.stream_request().last_band(), 32u);
  // An unset encoding reads as UNSPECIFIED, which the protocol defines as float32.
  EXPECT_EQ(in.stream_request().encoding(), v1::ENCODING_UNSPECIFIED);
  ASSERT_EQ(in.stream_request().selection().kind_case(), v1::Selection::kFrustum);
  EXPECT_TRUE(in.stream_request().selection().frustum().front_facing_only());
  EXPECT_EQ(in.stream_request().selection().frustum().aspect(), 1.5);

  v1::ClientMessage update;
  update.mutable_update_stream_range()->set_stream_id(7);
  update.mutable_update_stream_range()->set_last_band(40);
  ASSERT_TRUE(update.SerializeToString(&wire));
  ASSERT_TRUE(in.ParseFromString(wire));
  EXPECT_FALSE(in.update_stream_range().has_max_bytes_per_second());
  update.mutable_update_stream_range()->set_max_bytes_per_second(0);
  ASSERT_TRUE(update.SerializeToString(&wire));
  ASSERT_TRUE(in.ParseFromString(wire));
  EXPECT_TRUE(in.update_stream_range().has_max_bytes_per_second());

  v1::ServerMessage error;
  error.mutable_error()->set_code(v1::ERROR_CODE_NOT_FOUND);
  error.mutable_error()->set_message("no model 'x'");
  ASSERT_TRUE(error.SerializeToString(&wire));
  v1::ServerMessage error_in;
  ASSERT_TRUE(error_in.ParseFromString(wire));
  EXPECT_FALSE(error_in.error().has_stream_id());
  EXPECT_EQ(error_in.error().code(), v1::ERROR_CODE_NOT_FOUND);
}

TEST(Proto, MalformedBytesDoNotParse) {
  v1::ServerMessage out;
  out.mutable_band()->set_stream_id(1);
  out.mutable_band()->set_payload(std::string(100, 'x'));
  std::string wire;
  ASSERT_TRUE(out.SerializeToString(&wire));
  // The band is one length-delimited field: every truncation leaves it short.
  for (std::size_t cut = 1; cut < wire.size(); ++cut) {
    v1::ServerMessage in;
    EXPECT_FALSE(in.ParseFromString(wire.substr(0, cut))) << "cut " << cut;
  }
  v1::ServerMessage in;
  EXPECT_FALSE(in.ParseFromString(std::string("\xff\xff\xff", 3)));  // an unterminated tag
  EXPECT_FALSE(in.ParseFromString(std::string("\x0a\x7f\x01", 3)));  // length past the end
  EXPECT_FALSE(in.ParseFromString(std::string("\x0c", 1)));          // end-group without start
}

}  // namespace
}  // namespace chihat
