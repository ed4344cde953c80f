#pragma once
// Shared by the client tests: chihat-server as a child process over a temporary model directory,
// and chihat-client / chihat-server runs with stdout and stderr on one pipe (the shared
// support/child_process.hpp). The library's band values and the reference meshes come from
// support/test_support.hpp. One test thread each.

#include <gtest/gtest.h>

#include <signal.h>

#include <chrono>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "support/child_process.hpp"
#include "support/temp_dir.hpp"
#include "support/test_support.hpp"

namespace chihat::client::test {

using chihat::test::ChildProcess;
using chihat::test::data_dir;
using chihat::test::library_band;
using chihat::test::TempDir;

// Starts `program args` with stdout and stderr on one pipe: false (and a test failure) when the
// spawn fails.
inline bool start_with_output(ChildProcess& process, const std::string& program, const std::vector<std::string>& args) {
  chihat::test::SpawnOptions options;
  options.stderr_on_stdout = true;
  const bool started = process.start(chihat::test::command_line(program, args), options);
  EXPECT_TRUE(started) << program;
  return started;
}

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
    if (!start_with_output(*process_, CHIHAT_SERVER_PATH,
                           {"--models", models_.path().string(), "--cache-dir", cache_.path().string(), "--port",
                            std::to_string(port), "--workers", "2", "--rate-limit", "0", "--max-band", "24",
                            "--log-level", "warn",
                            // Restarted often: the start-up calibration (~0.3 s, seconds under ASan) is not
                            // what these tests are about (BandPlanner.CalibrationGivesPositiveConstants is).
                            "--no-calibrate"})) {
      return false;
    }
    if (const std::uint16_t listening = process_->wait_listening(std::chrono::seconds(30)); listening != 0) {
      port_ = listening;
      return true;
    }
    ADD_FAILURE() << "chihat-server did not start: " << process_->read_all(std::chrono::seconds(1));
    return false;
  }
  void kill() {
    if (process_) process_->kill9();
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

inline TriangleMesh knight() { return chihat::test::reference_mesh("knight-1k.ply"); }

}  // namespace chihat::client::test
