// chihat::wire (proto/wire/): both directions of the conversions agree, and untrusted input is
// refused naming the field.

#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "chihat/wire/wire.hpp"

namespace chihat::wire {
namespace {

TEST(Wire, SelectionsRoundTrip) {
  FrustumSelection frustum;
  frustum.eye = {0, 0, 3};
  frustum.direction = {0, 0, -1};
  frustum.up = {0, 1, 0};
  frustum.fov_y_degrees = 20;
  frustum.aspect = 1.5;
  frustum.near = 0.1;
  frustum.far = 10;
  frustum.front_facing_only = true;
  const Selection cases[] = {Selection::all(), Selection::indices({7, 3}, {{10, 20}}),
                             Selection::box({-1, -2, -3}, {1, 2, 3}), Selection::sphere({0.5, 0, 0}, 2),
                             Selection::frustum(frustum)};
  for (const Selection& selection : cases) {
    v1::Selection message;
    to_proto(selection, message);
    auto back = selection_from_proto(message);
    ASSERT_TRUE(back.ok()) << back.error().message;
    EXPECT_EQ(canonical_text(*back), canonical_text(selection));
  }
}

TEST(Wire, SelectionFromProtoRefusesNonFiniteAndInvertedRanges) {
  v1::Selection sphere;
  sphere.mutable_sphere()->set_radius(std::nan(""));
  auto r = selection_from_proto(sphere);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.error().message.find("sphere.radius"), std::string::npos);
  v1::Selection inverted;
  auto* range = inverted.mutable_triangles()->add_ranges();
  range->set_begin(5);
  range->set_end(3);
  EXPECT_EQ(selection_from_proto(inverted).error().code, ErrorCode::kInvalidArgument);
}

TEST(Wire, EncodingsRoundTripAndUnspecifiedIsFloat32) {
  for (BandEncoding e : {BandEncoding::kFloat64, BandEncoding::kFloat32, BandEncoding::kQuantized16}) {
    EXPECT_EQ(*encoding_from_proto(to_proto(e)), e);
  }
  EXPECT_EQ(*encoding_from_proto(v1::ENCODING_UNSPECIFIED), BandEncoding::kFloat32);
  EXPECT_EQ(encoding_from_proto(77).error().message, "unsupported encoding 77");
}

TEST(Wire, ModelSummaryRoundTripsAndIsChecked) {
  ModelSummary s;
  s.id = "knight-1k";
  s.name = "knight";
  s.content_hash = "ab12";
  s.triangles = 1000;
  s.vertices = 502;
  s.volume = 2.5;
  s.bbox_min = {-1, -1, 0};
  s.bbox_max = {1, 1, 2};
  s.frame_centre = {0, 0, 1};
  s.frame_period = 4;
  s.bands_available = 3;
  s.max_band = 64;
  v1::ModelInfo info;
  to_proto(s, info);
  auto back = summary_from_proto(info);
  ASSERT_TRUE(back.ok()) << back.error().message;
  EXPECT_EQ(back->id, s.id);
  EXPECT_EQ(back->frame_centre, s.frame_centre);
  EXPECT_EQ(back->frame_period, s.frame_period);
  EXPECT_EQ(back->bands_available, s.bands_available);
  EXPECT_EQ(back->max_band, s.max_band);
  info.set_frame_period(0);
  EXPECT_EQ(summary_from_proto(info).error().code, ErrorCode::kParse);
  info.set_frame_period(4);
  info.set_id("bad.id");
  EXPECT_FALSE(summary_from_proto(info).ok());
}

TEST(Wire, ModelIdRule) {
  EXPECT_TRUE(is_valid_model_id("a-Z_09"));
  EXPECT_TRUE(is_valid_model_id(std::string(kMaxModelIdLength, 'x')));
  EXPECT_FALSE(is_valid_model_id(std::string(kMaxModelIdLength + 1, 'x')));
  EXPECT_FALSE(is_valid_model_id(""));
  EXPECT_FALSE(is_valid_model_id("a.b"));
  EXPECT_FALSE(is_valid_model_id("a%62"));
}

TEST(Wire, PrintableExcerptReplacesControlBytesAndCuts) {
  EXPECT_EQ(printable_excerpt("a\nb\x80"), "a?b?");
  EXPECT_EQ(printable_excerpt(std::string(250, 'x')), std::string(200, 'x') + "...");
}

}  // namespace
}  // namespace chihat::wire
