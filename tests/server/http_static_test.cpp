// The web viewer's routes (server/core/http_static.cpp) through handle_request: the page at /
// and /view/{id}, assets under /web/, ETag → 304, content types, caching, and the refusals of
// every path that could leave the web root.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "core/http_api.hpp"
#include "core/http_endpoints.hpp"
#include "server_test_support.hpp"
#include "support/temp_dir.hpp"

namespace chihat::server {
namespace {

class HttpStaticTest : public ::testing::Test {
 protected:
  void SetUp() override {
    std::filesystem::create_directories(root_.path() / "vendor");
    std::ofstream(root_ / "index.html") << "<!doctype html><title>chihat</title>";
    std::ofstream(root_ / "app.js") << "export const x = 1;\n";
    std::ofstream(root_.path() / "vendor" / "lib.js") << "// lib\n";
    std::ofstream(root_ / ".hidden") << "secret";
    std::ofstream(outside_ / "secret.txt") << "outside the root";
    std::filesystem::create_symlink(outside_ / "secret.txt", root_ / "link.txt");
    ServiceOptions options = test::test_options();
    options.web_root = root_.path().string();
    service_ = std::make_unique<Service>(std::move(options));
  }
  Response get(std::string target, std::string if_none_match = {}, http::verb method = http::verb::get) {
    Request r{method, target, 11};
    r.set(http::field::host, "localhost");
    if (!if_none_match.empty()) r.set(http::field::if_none_match, if_none_match);
    r.prepare_payload();
    return handle_request(*service_, r, {"127.0.0.1"});
  }

  chihat::test::TempDir root_{"chihat-web-root-"};
  chihat::test::TempDir outside_{"chihat-web-outside-"};
  std::unique_ptr<Service> service_;
};

TEST_F(HttpStaticTest, PageAtRootAndViewPathsWithTypeAndCaching) {
  for (const char* target : {"/", "/view/knight-1k", "/view/knight-1k?band=8&mode=frustum", "/view"}) {
    const Response r = get(target);
    EXPECT_EQ(r.result(), http::status::ok) << target << ": " << r.body();
    EXPECT_EQ(r.body(), "<!doctype html><title>chihat</title>") << target;
    EXPECT_EQ(r[http::field::content_type], "text/html; charset=utf-8");
    EXPECT_EQ(r[http::field::cache_control], "public, no-cache");
    EXPECT_EQ(r["X-Content-Type-Options"], "nosniff");
    EXPECT_FALSE(r[http::field::etag].empty());
  }
  const Response js = get("/web/vendor/lib.js");
  EXPECT_EQ(js.result(), http::status::ok);
  EXPECT_EQ(js.body(), "// lib\n");
  EXPECT_EQ(js[http::field::content_type], "text/javascript; charset=utf-8");
}

TEST_F(HttpStaticTest, EtagRevalidatesTo304AndChangesWithTheFile) {
  const Response first = get("/web/app.js");
  ASSERT_EQ(first.result(), http::status::ok);
  const std::string etag(first[http::field::etag]);
  ASSERT_EQ(etag.front(), '"');
  const Response again = get("/web/app.js", etag);
  EXPECT_EQ(again.result(), http::status::not_modified);
  EXPECT_TRUE(again.body().empty());
  EXPECT_EQ(again[http::field::etag], etag);
  EXPECT_EQ(again[http::field::cache_control], "public, no-cache");
  EXPECT_EQ(get("/web/app.js", "W/" + etag).result(), http::status::not_modified);
  EXPECT_EQ(get("/web/app.js", "\"other\"").result(), http::status::ok);
  // Another file, or this one rewritten, has another tag.
  EXPECT_NE(get("/web/vendor/lib.js")[http::field::etag], etag);
  std::ofstream(root_ / "app.js") << "export const x = 22;\n";
  std::filesystem::last_write_time(root_ / "app.js", std::filesystem::last_write_time(root_ / "app.js") +
                                                         std::chrono::seconds(5));
  const Response rewritten = get("/web/app.js", etag);
  EXPECT_EQ(rewritten.result(), http::status::ok);
  EXPECT_EQ(rewritten.body(), "export const x = 22;\n");
}

TEST_F(HttpStaticTest, HeadHasTheLengthWithoutTheBody) {
  const Response r = get("/web/app.js", {}, http::verb::head);
  EXPECT_EQ(r.result(), http::status::ok);
  EXPECT_TRUE(r.body().empty());
  EXPECT_EQ(r[http::field::content_length], std::to_string(std::string("export const x = 1;\n").size()));
}

TEST_F(HttpStaticTest, RefusesTraversalEscapesHiddenFilesAndLinksOut) {
  // Each of these would name a file outside the root or one not meant to be served.
  for (const char* target : {"/web/../index.html", "/web/..", "/web/vendor/../../secret.txt", "/web/.hidden",
                             "/web/%2e%2e/index.html", "/web/vendor%2flib.js", "/web/vendor%2Flib.js",
                             "/web/app.js%00.png", "/web/app%5c..%5capp.js", "/web/a/b/c/d/e.js"}) {
    const Response r = get(target);
    EXPECT_TRUE(r.result() == http::status::bad_request || r.result() == http::status::not_found)
        << target << " answered " << r.result_int() << ": " << r.body();
    EXPECT_EQ(r.body().find("outside the root"), std::string::npos) << target;
    EXPECT_EQ(r.body().find("secret\""), std::string::npos) << target;
  }
  const Response link = get("/web/link.txt");
  EXPECT_EQ(link.result(), http::status::not_found) << link.body();
  EXPECT_EQ(link.body().find("outside the root"), std::string::npos);
  EXPECT_EQ(get("/web/missing.js").result(), http::status::not_found);
  EXPECT_EQ(get("/web/vendor").result(), http::status::not_found);  // a directory
  EXPECT_EQ(get("/web").result(), http::status::not_found);
  EXPECT_EQ(get("/web/app.js", {}, http::verb::post).result(), http::status::method_not_allowed);
}

TEST_F(HttpStaticTest, ThePagesOwnWebSocketIsAllowedAndOtherOriginsStillNeedCorsOrigin) {
  // test_options() allows https://viewer.example only.
  Request up{http::verb::get, "/v1/stream", 11};
  up.set(http::field::host, "127.0.0.1:8080");
  up.set(http::field::upgrade, "websocket");
  up.set(http::field::sec_websocket_protocol, "chihat.v1");
  up.set(http::field::origin, "http://127.0.0.1:8080");
  EXPECT_FALSE(check_upgrade(*service_, up).has_value());
  for (const char* other : {"http://127.0.0.1:8081", "http://evil.example", "http://127.0.0.1:8080.evil.example",
                            "ftp://127.0.0.1:8080", "127.0.0.1:8080"}) {
    up.set(http::field::origin, other);
    const auto refused = check_upgrade(*service_, up);
    ASSERT_TRUE(refused.has_value()) << other;
    EXPECT_EQ(refused->result(), http::status::forbidden) << other;
  }
  up.set(http::field::origin, "https://viewer.example");
  EXPECT_FALSE(check_upgrade(*service_, up).has_value());
  EXPECT_TRUE(api::is_same_origin("https://h:1", "h:1"));
  EXPECT_FALSE(api::is_same_origin("http://", ""));
}

TEST_F(HttpStaticTest, WithoutAWebRootThePageIsANotFound) {
  ServiceOptions options = test::test_options();
  Service bare(std::move(options));
  Request r{http::verb::get, "/", 11};
  r.set(http::field::host, "localhost");
  const Response page = handle_request(bare, r, {"127.0.0.1"});
  EXPECT_EQ(page.result(), http::status::not_found);
  EXPECT_NE(page.body().find("--web-root"), std::string::npos) << page.body();
  // The API is unaffected.
  Request models{http::verb::get, "/v1/models", 11};
  models.set(http::field::host, "localhost");
  EXPECT_EQ(handle_request(bare, models, {"127.0.0.1"}).result(), http::status::ok);
}

}  // namespace
}  // namespace chihat::server
