#pragma once
// A chihat-server child process for the durability and replica tests: port 0, no calibration, no
// precomputation, no rate limit, a write token, stderr appended to a log file the test reads
// (the "catalog: skipping ..." lines), plus the test's own flags; and the little those tests
// share: a file's bytes, a reference mesh's path, a write request with the token. Requires
// CHIHAT_SERVER_PATH and CHIHAT_TEST_DATA_DIR. Ownership: a ChildProcess (SIGKILLed and reaped
// when destroyed). One thread.

#include <chrono>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include "support/child_process.hpp"
#include "support/test_support.hpp"
#include "support/ws_test_client.hpp"

namespace chihat::server::test {

inline constexpr const char* kWriteToken = "durability-test-token";

inline std::string read_file(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

inline std::filesystem::path reference(const std::string& name) {
  return chihat::test::data_dir() / "reference" / name;
}

// PUT, PATCH or DELETE with the token.
inline chihat::test::HttpResult write(std::uint16_t port, chihat::test::http::verb method, const std::string& target,
                                      std::string body = {}) {
  return chihat::test::http_request(port, method, target, std::move(body),
                                    {{boost::beast::http::field::authorization, std::string("Bearer ") + kWriteToken}});
}

class ServerChild : public chihat::test::ChildProcess {
 public:
  ServerChild(std::vector<std::string> flags, std::filesystem::path log) : log_(std::move(log)) {
    std::vector<std::string> args = {"--port",           "0",  "--log-level",  "info", "--no-calibrate",
                                     "--precompute-bands", "-1", "--rate-limit", "0",    "--workers",
                                     "2",                "--shutdown-timeout", "1", "--token", kWriteToken};
    args.insert(args.end(), flags.begin(), flags.end());
    chihat::test::SpawnOptions options;
    options.stderr_log = log_;
    start(chihat::test::command_line(CHIHAT_SERVER_PATH, args), options);
    port_ = wait_listening(std::chrono::seconds(30));
  }
  std::uint16_t port() const { return port_; }
  // The whole log so far (every start of a server on this log file).
  std::string log() const {
    std::ifstream in(log_, std::ios::binary);
    return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  }

 private:
  std::filesystem::path log_;
  std::uint16_t port_ = 0;
};

}  // namespace chihat::server::test
