#pragma once
// A child process for tests and benchmarks (chihat-server, chihat-client, chihat-view under
// xvfb-run): spawned from an argv (argv[0] is the program's path) with stdout on a pipe, stderr
// inherited, merged into that pipe or appended to a log file, and an optional replacement
// environment. Its output is read line by line with deadlines (the server's
// "listening on http://127.0.0.1:PORT" line included); it is stopped with SIGTERM or SIGKILL and
// reaped with or without a timeout. The destructor SIGKILLs and reaps a child still running.
// Ownership: owns the process and its pipe; movable neither nor copyable. Thread safety: one
// thread. No GoogleTest dependency (bench/ uses it too): failures are return values.

#include <sys/types.h>

#include <chrono>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

namespace chihat::test {

struct SpawnOptions {
  // Where the child's stderr goes: inherited (the default), onto the stdout pipe, or appended
  // to stderr_log (created 0644 when missing).
  bool stderr_on_stdout = false;
  std::filesystem::path stderr_log;
  // "NAME=value" entries replacing this process's environment; nullopt: inherit it.
  std::optional<std::vector<std::string>> environment;
};

class ChildProcess {
 public:
  ChildProcess() = default;
  // start(argv, options); check running() for the outcome.
  explicit ChildProcess(const std::vector<std::string>& argv, const SpawnOptions& options = {});
  ~ChildProcess();
  ChildProcess(const ChildProcess&) = delete;
  ChildProcess& operator=(const ChildProcess&) = delete;

  // Spawns argv[0] with argv; false when the pipe or the spawn fails (nothing runs then).
  bool start(const std::vector<std::string>& argv, const SpawnOptions& options = {});

  // The next line of output (without the newline; a last unterminated line counts), or nullopt
  // at the end of output or after `timeout`. Every line returned is kept in output().
  std::optional<std::string> read_line(std::chrono::milliseconds timeout = std::chrono::seconds(30));
  // Reads lines until the end of output (each within `timeout`): output() then.
  std::string read_all(std::chrono::milliseconds timeout = std::chrono::seconds(60));
  // Everything read_line has returned so far, one '\n' after each line.
  const std::string& output() const { return lines_; }
  // Reads lines until chihat-server's "listening on http://127.0.0.1:PORT": the port, or 0 when
  // the output ends or `timeout` passes first.
  std::uint16_t wait_listening(std::chrono::milliseconds timeout = std::chrono::seconds(20));

  pid_t pid() const { return pid_; }
  bool running() const { return pid_ > 0; }
  // Sends `signal` to a running child (does not wait).
  void signal(int signal);
  // SIGKILL, then reaps the child.
  void kill9();
  // SIGTERM, then wait_exit(timeout).
  int terminate(std::chrono::milliseconds timeout = std::chrono::seconds(20));
  // Waits up to `timeout` for the child to exit: its exit status, or -1 when it was killed by a
  // signal or did not exit in time (it is SIGKILLed then) or there is no child.
  int wait_exit(std::chrono::milliseconds timeout = std::chrono::seconds(20));
  // Blocks until the child exits: its exit status, 128 + the signal when a signal ended it, the
  // last status when it was already reaped (-1 when there never was a child).
  int wait();
  // Collects the raw output (not split into lines; appended to output()) until the child itself
  // has exited and the pipe holds nothing more, within `timeout`: a grandchild such as Xvfb may
  // keep the pipe open after the child is gone, so the end of output is not waited for. The exit
  // status (128 + signal), or -1 when the timeout passed (the child is SIGKILLed then).
  int collect_until_exit(std::chrono::milliseconds timeout);

 private:
  void close_output();
  int reap(int raw_status);

  pid_t pid_ = -1;
  int out_fd_ = -1;
  int last_status_ = -1;
  std::string pending_;  // read from the pipe, not yet returned as a line
  std::string lines_;
};

// {program, args...}: an argv for ChildProcess.
std::vector<std::string> command_line(const std::string& program, const std::vector<std::string>& args);

// The lines this process's environment has, less every NAME=... of `unset`: a base for
// SpawnOptions::environment.
std::vector<std::string> environment_without(const std::vector<std::string>& unset);

}  // namespace chihat::test
