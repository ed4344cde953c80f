#pragma once
// Shared by the client tests: child processes with a line-readable stdout (chihat-server,
// chihat-client), a temporary model directory, and the library's own band values.

#include <gtest/gtest.h>

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <complex>
#include <filesystem>
#include <numeric>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "chihat/bands/bands.hpp"
#include "chihat/exact/exact_transform.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/exact/model_frame.hpp"
#include "support/temp_dir.hpp"

extern char** environ;

namespace chihat::client::test {

inline std::filesystem::path data_dir() { return CHIHAT_TEST_DATA_DIR; }

// A process with stdout and stderr on one pipe. Killed (SIGKILL) at destruction if still running.
class ChildProcess {
 public:
  ChildProcess() = default;
  ChildProcess(const ChildProcess&) = delete;
  ChildProcess& operator=(const ChildProcess&) = delete;
  ~ChildProcess() {
    kill(SIGKILL);
    wait();
    if (fd_ >= 0) ::close(fd_);
  }

  // False (and a test failure) when the spawn fails.
  bool start(const std::string& program, const std::vector<std::string>& args) {
    int out[2];
    if (pipe(out) != 0) return false;
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_adddup2(&actions, out[1], STDOUT_FILENO);
    posix_spawn_file_actions_adddup2(&actions, out[1], STDERR_FILENO);
    posix_spawn_file_actions_addclose(&actions, out[0]);
    std::vector<std::string> all = {program};
    all.insert(all.end(), args.begin(), args.end());
    std::vector<char*> argv;
    for (auto& a : all) argv.push_back(a.data());
    argv.push_back(nullptr);
    const int rc = posix_spawn(&pid_, program.c_str(), &actions, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&actions);
    ::close(out[1]);
    fd_ = out[0];
    EXPECT_EQ(rc, 0) << program;
    return rc == 0;
  }

  // The next line of output (without the newline), or nullopt at EOF or after `timeout`.
  std::optional<std::string> read_line(std::chrono::milliseconds timeout = std::chrono::seconds(30)) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    for (;;) {
      if (const auto nl = pending_.find('\n'); nl != std::string::npos) {
        std::string line = pending_.substr(0, nl);
        pending_.erase(0, nl + 1);
        all_ += line + "\n";
        return line;
      }
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
      if (left.count() <= 0 || fd_ < 0) return std::nullopt;
      pollfd p{fd_, POLLIN, 0};
      if (poll(&p, 1, static_cast<int>(left.count())) <= 0) continue;
      char buf[4096];
      const ssize_t n = ::read(fd_, buf, sizeof buf);
      if (n <= 0) {
        if (!pending_.empty()) {
          std::string line = std::move(pending_);
          pending_.clear();
          all_ += line + "\n";
          return line;
        }
        return std::nullopt;
      }
      pending_.append(buf, static_cast<std::size_t>(n));
    }
  }
  // Everything until EOF (bounded by `timeout`), appended to what was read before.
  std::string read_all(std::chrono::milliseconds timeout = std::chrono::seconds(60)) {
    while (read_line(timeout)) {
    }
    return all_;
  }
  void kill(int sig) {
    if (pid_ > 0) ::kill(pid_, sig);
  }
  // The exit status (128 + signal when killed), -1 when there is no process.
  int wait() {
    if (pid_ <= 0) return status_;
    int st = 0;
    waitpid(pid_, &st, 0);
    pid_ = -1;
    status_ = WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
    return status_;
  }

 private:
  pid_t pid_ = -1;
  int fd_ = -1;
  int status_ = -1;
  std::string pending_;
  std::string all_;
};

using chihat::test::TempDir;

// chihat-server as a child process over a directory holding knight-1k and the unit cube, on
// 127.0.0.1 (port 0 picks one; restart() reuses it).
class ServerProcess {
 public:
  ServerProcess() : models_("chihat-client-test-models-"), cache_("chihat-client-test-cache-") {
    for (const char* name : {"knight-1k.ply", "unit-cube.off"}) {
      std::filesystem::copy_file(data_dir() / "reference" / name, models_.path() / name);
    }
  }
  bool start(int port = 0) {
    process_ = std::make_unique<ChildProcess>();
    if (!process_->start(CHIHAT_SERVER_PATH, {"--models", models_.path().string(), "--cache-dir",
                                              cache_.path().string(), "--port", std::to_string(port),
                                              "--workers", "2", "--rate-limit", "0", "--max-band", "24",
                                              "--log-level", "warn"})) {
      return false;
    }
    while (auto line = process_->read_line()) {
      const std::string prefix = "listening on http://127.0.0.1:";
      if (line->rfind(prefix, 0) == 0) {
        port_ = std::stoi(line->substr(prefix.size()));
        return true;
      }
    }
    ADD_FAILURE() << "chihat-server did not start: " << process_->read_all(std::chrono::seconds(1));
    return false;
  }
  void kill() {
    if (process_) {
      process_->kill(SIGKILL);
      process_->wait();
    }
  }
  bool restart() {
    kill();
    return start(port_);
  }
  int port() const { return port_; }
  std::string url() const { return "ws://127.0.0.1:" + std::to_string(port_); }

 private:
  TempDir models_;
  TempDir cache_;
  std::unique_ptr<ChildProcess> process_;
  int port_ = 0;
};

// The library's band b of a whole solid in the frame (centre, period): the exact fan from the
// frame centre, as the server's values are defined (proto/README.md).
inline std::vector<std::complex<double>> library_band(const TriangleMesh& mesh, const ModelFrame& frame, int b) {
  std::vector<std::uint32_t> all(mesh.triangles.size());
  std::iota(all.begin(), all.end(), 0u);
  const ExactTransform transform(mesh, all, frame.centre());
  const auto ks = band_wavenumbers(b);
  return fourier_coefficients(transform, frame, ks);
}

inline TriangleMesh knight() {
  auto solid = load_solid(data_dir() / "reference" / "knight-1k.ply");
  EXPECT_TRUE(solid.ok());
  return solid ? solid->mesh : TriangleMesh{};
}

}  // namespace chihat::client::test
