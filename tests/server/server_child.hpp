#pragma once
// A chihat-server child process for the durability and replica tests: port 0, no calibration, no
// precomputation, no rate limit, a write token, stderr appended to a log file the test reads
// (the "catalog: skipping ..." lines), plus the test's own flags. Requires CHIHAT_SERVER_PATH.
// Ownership: a ChildProcess (SIGKILLed and reaped when destroyed). One thread.

#include <chrono>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include "support/child_process.hpp"

namespace chihat::server::test {

inline constexpr const char* kWriteToken = "durability-test-token";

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
