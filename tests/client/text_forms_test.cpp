// The client library's pure parts: URL, band range and selection text, the LOD schedule.

#include <gtest/gtest.h>

#include "chihat/client/stream_client.hpp"

namespace chihat::client {
namespace {

TEST(ClientUrl, AcceptsWsAndHttpBases) {
  auto ws = parse_server_url("ws://127.0.0.1:8080");
  ASSERT_TRUE(ws.ok()) << ws.error().message;
  EXPECT_EQ(ws->host, "127.0.0.1");
  EXPECT_EQ(ws->port, 8080);
  auto http = parse_server_url("http://example.org/");
  ASSERT_TRUE(http.ok());
  EXPECT_EQ(http->host, "example.org");
  EXPECT_EQ(http->port, 80);
  auto stream = parse_server_url("WS://localhost:9/v1/stream");
  ASSERT_TRUE(stream.ok());
  EXPECT_EQ(stream->port, 9);
  auto v6 = parse_server_url("ws://[::1]:7000");
  ASSERT_TRUE(v6.ok());
  EXPECT_EQ(v6->host, "::1");
  EXPECT_EQ(v6->text(), "http://[::1]:7000");
}

TEST(ClientUrl, RejectsWithTheReason) {
  const std::pair<const char*, const char*> cases[] = {
      {"127.0.0.1:8080", "expected ws://"},
      {"wss://h:1", "TLS is not supported"},
      {"ftp://h:1", "scheme must be ws or http"},
      {"ws://:80", "empty host"},
      {"ws://h:", "empty port"},
      {"ws://h:0", "not a number in 1..65535"},
      {"ws://h:65536", "not a number in 1..65535"},
      {"ws://h:8x", "not a number"},
      {"ws://h:1/other", "is not the server's base"},
      {"ws://h:1/?a=b", "queries"},
      {"ws://u@h:1", "user info"},
      {"ws://::1:80", "brackets"},
      {"ws://[::1", "unterminated"},
      {"ws://a b:1", "not allowed in a host name"},
  };
  for (const auto& [url, why] : cases) {
    auto r = parse_server_url(url);
    ASSERT_FALSE(r.ok()) << url;
    EXPECT_EQ(r.error().code, ErrorCode::kInvalidArgument);
    EXPECT_NE(r.error().message.find(why), std::string::npos) << url << ": " << r.error().message;
    EXPECT_NE(r.error().message.find(url), std::string::npos) << "the message quotes the URL: " << r.error().message;
  }
}

TEST(ClientBandRange, Forms) {
  auto ab = parse_band_range("3:12");
  ASSERT_TRUE(ab.ok());
  EXPECT_EQ(ab->first, 3);
  EXPECT_EQ(ab->last, 12);
  auto open = parse_band_range("4:");
  ASSERT_TRUE(open.ok());
  EXPECT_EQ(open->first, 4);
  EXPECT_EQ(open->last, -1);
  auto single = parse_band_range("16");
  ASSERT_TRUE(single.ok());
  EXPECT_EQ(single->first, 0);
  EXPECT_EQ(single->last, 16);
  for (const char* bad : {"", "a:b", "5:3", "-1:4", "0:513", ":4", "1:2:3", "4 "}) {
    EXPECT_FALSE(parse_band_range(bad).ok()) << bad;
  }
}

TEST(ClientSelection, TheServersTextForms) {
  EXPECT_TRUE(parse_selection_text("")->is_all());
  EXPECT_TRUE(parse_selection_text("all")->is_all());
  auto runs = parse_selection_text("indices:0..10,12,20..22");
  ASSERT_TRUE(runs.ok());
  EXPECT_EQ(canonical_text(*runs), "indices:0..10,12..13,20..22");
  auto box = parse_selection_text("box:0,0,0,1,1,0.5");
  ASSERT_TRUE(box.ok());
  EXPECT_EQ(box->kind(), Selection::Kind::kBox);
  EXPECT_EQ(box->box_selection().max.z, 0.5);
  auto sphere = parse_selection_text("sphere:0.5,0.5,0.5,0.25");
  ASSERT_TRUE(sphere.ok());
  EXPECT_EQ(sphere->sphere_selection().radius, 0.25);
  auto frustum = parse_selection_text("frustum:0,0,5,0,0,-1,0,1,0,60,1,0.1,10,front=1");
  ASSERT_TRUE(frustum.ok()) << frustum.error().message;
  EXPECT_TRUE(frustum->frustum_selection().front_facing_only);
  EXPECT_EQ(frustum->frustum_selection().far, 10);
}

TEST(ClientSelection, RejectsWithTheReason) {
  const std::pair<const char*, const char*> cases[] = {
      {"cube:1,2", "unknown kind"},
      {"box:0,0,0,1,1", "expected 6 numbers, got 5"},
      {"box:0,0,0,1,1,nan", "not a finite number"},
      {"box:1,0,0,0,1,1", "min"},
      {"sphere:0,0,0,-1", "radius"},
      {"indices:5..5", "a < b"},
      {"indices:x", "not a triangle index"},
      {"frustum:0,0,5,0,0,-1,0,1,0,60,1,0.1,10,front=2", "front must be 0 or 1"},
      {"frustum:0,0,5,0,0,-1,0,1,0,200,1,0.1,10", "field of view"},
      {"nothing", "expected all"},
  };
  for (const auto& [text, why] : cases) {
    auto r = parse_selection_text(text);
    ASSERT_FALSE(r.ok()) << text;
    EXPECT_NE(r.error().message.find(why), std::string::npos) << text << ": " << r.error().message;
  }
  auto many = parse_selection_text("indices:1,2,3,4", 3);
  ASSERT_FALSE(many.ok());
  EXPECT_EQ(many.error().code, ErrorCode::kLimit);
}

TEST(LodScheduler, GeometricLevelsAndTheFinalBand) {
  auto s = LodScheduler::create(0, 32);
  ASSERT_TRUE(s.ok());
  EXPECT_EQ(s->planned_levels(), (std::vector<int>{4, 8, 16, 32}));
  auto odd = LodScheduler::create(0, 20, {.first_level = 3, .growth = 1.5, .levels = {}});
  ASSERT_TRUE(odd.ok());
  EXPECT_EQ(odd->planned_levels(), (std::vector<int>{3, 5, 7, 10, 15, 20}));
  auto from = LodScheduler::create(6, 24);
  ASSERT_TRUE(from.ok());
  EXPECT_EQ(from->planned_levels(), (std::vector<int>{6, 12, 24}));
  auto tiny = LodScheduler::create(0, 1);
  ASSERT_TRUE(tiny.ok());
  EXPECT_EQ(tiny->planned_levels(), (std::vector<int>{1}));
}

TEST(LodScheduler, SkipsOvertakenLevelsAndNeverRepeats) {
  auto s = *LodScheduler::create(0, 32);
  EXPECT_EQ(s.next(-1, false), std::nullopt);
  EXPECT_EQ(s.next(3, false), std::nullopt);  // below the first level
  EXPECT_EQ(s.next(5, false), 4);
  s.mark_done(4);
  EXPECT_EQ(s.next(7, false), std::nullopt);  // 8 not held yet
  // The stream ran ahead while level 4 was built: 8 is overtaken, 16 is due.
  EXPECT_EQ(s.next(17, false), 16);
  s.mark_done(16);
  EXPECT_EQ(s.next(31, false), std::nullopt);
  EXPECT_FALSE(s.finished());
  EXPECT_EQ(s.next(32, true), 32);
  s.mark_done(32);
  EXPECT_TRUE(s.finished());
  EXPECT_EQ(s.next(32, true), std::nullopt);
}

TEST(LodScheduler, AStreamEndingEarlyGetsItsBestBand) {
  auto s = *LodScheduler::create(0, 32);
  EXPECT_EQ(s.next(12, true), 8);  // planned first,
  s.mark_done(8);
  EXPECT_EQ(s.next(12, true), 12);  // then the best held band
  s.mark_done(12);
  EXPECT_EQ(s.next(12, true), std::nullopt);
}

TEST(LodScheduler, ExplicitLevelsAndErrors) {
  auto s = LodScheduler::create(0, 24, {.first_level = 2, .growth = 2, .levels = {12, 5, 40, 5}});
  ASSERT_TRUE(s.ok());
  EXPECT_EQ(s->planned_levels(), (std::vector<int>{5, 12, 24}));  // 40 clamped to the range
  auto low = LodScheduler::create(0, 24, {.first_level = 2, .growth = 2, .levels = {3, 9}});
  ASSERT_TRUE(low.ok());
  EXPECT_EQ(low->planned_levels(), (std::vector<int>{3, 9}));  // the final level is the largest asked
  // Explicit levels are all built, in order, even when the stream ran ahead.
  auto all = *LodScheduler::create(0, 24, {.first_level = 2, .growth = 2, .levels = {3, 9}});
  EXPECT_EQ(all.next(24, true), 3);
  all.mark_done(3);
  EXPECT_EQ(all.next(24, true), 9);
  all.mark_done(9);
  EXPECT_TRUE(all.finished());
  EXPECT_FALSE(LodScheduler::create(5, 4).ok());
  EXPECT_FALSE(LodScheduler::create(0, 600).ok());
  EXPECT_FALSE(LodScheduler::create(0, 8, {.first_level = 2, .growth = 1.0, .levels = {}}).ok());
  EXPECT_FALSE(LodScheduler::create(0, 8, {.first_level = 2, .growth = 2, .levels = {-1}}).ok());
}

}  // namespace
}  // namespace chihat::client
