#pragma once
// A real redis-server for tests (never a mock): no TCP port (--port 0), a unix socket in the
// test's temporary directory, no persistence (--save '' --appendonly no), its log in a file
// beside the socket. start() waits for its "ready to accept connections" line; stop() SIGKILLs
// it (a crash, or Redis going away under load) and start() may bring it back on the same
// socket, empty.
// available() is false when redis-server is not installed (the tests then skip, saying so).
// Ownership: owns the process (killed when destroyed). One thread.

#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <thread>

#include "support/child_process.hpp"

namespace chihat::test {

class RedisServer {
 public:
  explicit RedisServer(std::filesystem::path directory) : directory_(std::move(directory)) {}
  static bool available() { return ::access(program(), X_OK) == 0; }
  static const char* program() { return "/usr/bin/redis-server"; }

  bool start() {
    std::filesystem::remove(socket());
    const std::filesystem::path log = directory_ / "redis.log";
    std::filesystem::remove(log);
    process_.start(command_line(program(), {"--port", "0", "--unixsocket", socket().string(), "--unixsocketperm", "700",
                                            "--save", "", "--appendonly", "no", "--dir", directory_.string(),
                                            "--logfile", log.string()}));
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
    while (std::chrono::steady_clock::now() < deadline) {
      std::ifstream in(log);
      const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
      if (text.find("eady to accept connections") != std::string::npos) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return false;
  }
  void stop() { process_.kill9(); }
  std::filesystem::path socket() const { return directory_ / "redis.sock"; }
  std::string url() const { return "unix://" + socket().string(); }

 private:
  std::filesystem::path directory_;
  ChildProcess process_;
};

}  // namespace chihat::test
