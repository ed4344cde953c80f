#include "support/child_process.hpp"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <thread>

extern char** environ;

namespace chihat::test {

namespace {
using Clock = std::chrono::steady_clock;

int milliseconds_until(Clock::time_point deadline) {
  const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now()).count();
  return left > 0 ? static_cast<int>(left) : 0;
}
}  // namespace

ChildProcess::ChildProcess(const std::vector<std::string>& argv, const SpawnOptions& options) { start(argv, options); }

ChildProcess::~ChildProcess() {
  kill9();
  close_output();
}

bool ChildProcess::start(const std::vector<std::string>& argv, const SpawnOptions& options) {
  if (argv.empty() || running()) return false;
  int out[2];
  if (pipe(out) != 0) return false;
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_adddup2(&actions, out[1], STDOUT_FILENO);
  if (options.stderr_on_stdout) {
    posix_spawn_file_actions_adddup2(&actions, out[1], STDERR_FILENO);
  } else if (!options.stderr_log.empty()) {
    posix_spawn_file_actions_addopen(&actions, STDERR_FILENO, options.stderr_log.c_str(), O_WRONLY | O_CREAT | O_APPEND,
                                     0644);
  }
  posix_spawn_file_actions_addclose(&actions, out[0]);
  // posix_spawn takes char* const[]: copies the caller's strings stay untouched.
  std::vector<std::string> args = argv;
  std::vector<char*> arg_pointers;
  for (auto& a : args) arg_pointers.push_back(a.data());
  arg_pointers.push_back(nullptr);
  std::vector<std::string> env = options.environment.value_or(std::vector<std::string>{});
  std::vector<char*> env_pointers;
  for (auto& e : env) env_pointers.push_back(e.data());
  env_pointers.push_back(nullptr);
  char** envp = options.environment ? env_pointers.data() : environ;
  const int spawned = posix_spawn(&pid_, args[0].c_str(), &actions, nullptr, arg_pointers.data(), envp);
  posix_spawn_file_actions_destroy(&actions);
  close(out[1]);
  close_output();
  if (spawned != 0) {
    pid_ = -1;
    close(out[0]);
    return false;
  }
  out_fd_ = out[0];
  pending_.clear();
  lines_.clear();
  return true;
}

std::optional<std::string> ChildProcess::read_line(std::chrono::milliseconds timeout) {
  const auto deadline = Clock::now() + timeout;
  for (;;) {
    if (const auto newline = pending_.find('\n'); newline != std::string::npos) {
      std::string line = pending_.substr(0, newline);
      pending_.erase(0, newline + 1);
      lines_ += line + "\n";
      return line;
    }
    if (out_fd_ < 0 || Clock::now() >= deadline) return std::nullopt;
    pollfd p{out_fd_, POLLIN, 0};
    if (poll(&p, 1, milliseconds_until(deadline)) <= 0) continue;
    char buf[4096];
    const ssize_t n = read(out_fd_, buf, sizeof buf);
    if (n <= 0) {
      close_output();
      if (pending_.empty()) return std::nullopt;
      std::string line = std::move(pending_);
      pending_.clear();
      lines_ += line + "\n";
      return line;
    }
    pending_.append(buf, static_cast<std::size_t>(n));
  }
}

std::string ChildProcess::read_all(std::chrono::milliseconds timeout) {
  while (read_line(timeout)) {
  }
  return lines_;
}

std::uint16_t ChildProcess::wait_listening(std::chrono::milliseconds timeout) {
  const std::string prefix = "listening on http://127.0.0.1:";
  const auto deadline = Clock::now() + timeout;
  while (auto line = read_line(std::chrono::milliseconds(milliseconds_until(deadline)))) {
    if (line->rfind(prefix, 0) == 0) return static_cast<std::uint16_t>(std::stoi(line->substr(prefix.size())));
  }
  return 0;
}

void ChildProcess::signal(int signal) {
  if (pid_ > 0) ::kill(pid_, signal);
}

void ChildProcess::kill9() {
  if (pid_ <= 0) return;
  ::kill(pid_, SIGKILL);
  wait();
}

int ChildProcess::terminate(std::chrono::milliseconds timeout) {
  if (pid_ <= 0) return -1;
  ::kill(pid_, SIGTERM);
  return wait_exit(timeout);
}

int ChildProcess::wait_exit(std::chrono::milliseconds timeout) {
  if (pid_ <= 0) return -1;
  const auto deadline = Clock::now() + timeout;
  int status = 0;
  pid_t done = 0;
  while ((done = waitpid(pid_, &status, WNOHANG)) == 0 && Clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  if (done == 0) {
    kill9();
    return -1;
  }
  reap(status);
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

int ChildProcess::wait() {
  if (pid_ <= 0) return last_status_;
  int status = 0;
  waitpid(pid_, &status, 0);
  return reap(status);
}

int ChildProcess::collect_until_exit(std::chrono::milliseconds timeout) {
  const auto deadline = Clock::now() + timeout;
  int status = 0;
  pid_t done = 0;
  while (out_fd_ >= 0 && Clock::now() < deadline) {
    pollfd p{out_fd_, POLLIN, 0};
    if (poll(&p, 1, done ? 0 : 50) > 0) {
      char buf[4096];
      const ssize_t n = read(out_fd_, buf, sizeof buf);
      if (n <= 0) close_output();
      else lines_.append(buf, static_cast<std::size_t>(n));
    } else if (done) {
      break;
    }
    if (!done) done = waitpid(pid_, &status, WNOHANG);
  }
  close_output();
  while (done == 0 && (done = waitpid(pid_, &status, WNOHANG)) == 0 && Clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  if (done == 0) {
    kill9();
    return -1;
  }
  return reap(status);
}

void ChildProcess::close_output() {
  if (out_fd_ >= 0) close(out_fd_);
  out_fd_ = -1;
}

int ChildProcess::reap(int raw_status) {
  pid_ = -1;
  last_status_ = WIFEXITED(raw_status) ? WEXITSTATUS(raw_status) : 128 + WTERMSIG(raw_status);
  return last_status_;
}

std::vector<std::string> command_line(const std::string& program, const std::vector<std::string>& args) {
  std::vector<std::string> argv = {program};
  argv.insert(argv.end(), args.begin(), args.end());
  return argv;
}

std::vector<std::string> environment_without(const std::vector<std::string>& unset) {
  std::vector<std::string> kept;
  for (char** e = environ; *e; ++e) {
    const std::string entry = *e;
    bool drop = false;
    for (const auto& name : unset) drop = drop || entry.rfind(name + "=", 0) == 0;
    if (!drop) kept.push_back(entry);
  }
  return kept;
}

}  // namespace chihat::test
