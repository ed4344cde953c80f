#pragma once
// The server tests' names for the shared loopback clients of support/ws_test_client.hpp (kept so
// that server test files written against chihat::server::test keep compiling unchanged), and
// net_test_names: the short names every network test file uses, taken in one line with
// `using namespace test::net_test_names;`.

#include <chrono>

#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>

#include "support/ws_test_client.hpp"

namespace chihat::server::test {

using chihat::test::http_request;
using chihat::test::HttpResult;
using chihat::test::kNetTimeout;
using chihat::test::run_for;
using chihat::test::stream_request;
using chihat::test::WsClient;

}  // namespace chihat::server::test

namespace chihat::server::test::net_test_names {

namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
namespace net = boost::asio;
using tcp = net::ip::tcp;
using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;

inline constexpr std::chrono::milliseconds kTimeout = kNetTimeout;
using chihat::test::http_request;
using chihat::test::HttpResult;
using chihat::test::run_for;
using chihat::test::stream_request;
using chihat::test::WsClient;

}  // namespace chihat::server::test::net_test_names
