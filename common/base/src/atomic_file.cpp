#include "chihat/base/atomic_file.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <string>
#include <system_error>

namespace chihat {

std::optional<ReplaceFileFailure> replace_file(const std::filesystem::path& path, const std::filesystem::path& temporary,
                                               std::span<const std::byte> bytes, TemporaryMode mode) {
  const int flags = O_WRONLY | O_CREAT | O_CLOEXEC | (mode == TemporaryMode::kExclusive ? O_EXCL : O_TRUNC);
  const int fd = ::open(temporary.c_str(), flags, 0644);
  if (fd < 0) return ReplaceFileFailure{"create", errno};
  const auto fail = [&](std::string_view step, int error, bool close_fd) {
    if (close_fd) ::close(fd);
    ::unlink(temporary.c_str());
    return ReplaceFileFailure{step, error};
  };
  for (std::size_t written = 0; written < bytes.size();) {
    const ssize_t n = ::write(fd, bytes.data() + written, bytes.size() - written);
    if (n < 0) {
      if (errno == EINTR) continue;
      return fail("write", errno, true);
    }
    written += static_cast<std::size_t>(n);
  }
  if (::fsync(fd) != 0) return fail("fsync", errno, true);
  if (::close(fd) != 0) return fail("close", errno, false);
  if (::rename(temporary.c_str(), path.c_str()) != 0) return fail("rename", errno, false);
  // Make the rename itself durable; failure here leaves a correct file, so it is not an error.
  std::filesystem::path directory = path.parent_path();
  if (directory.empty()) directory = ".";
  if (const int dir_fd = ::open(directory.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC); dir_fd >= 0) {
    ::fsync(dir_fd);
    ::close(dir_fd);
  }
  return std::nullopt;
}

Result<bool> write_file_atomically(const std::filesystem::path& path, std::string_view contents) {
  const std::string name = path.string();
  const std::string temporary = name + ".tmp." + std::to_string(::getpid());
  const auto failure = replace_file(path, temporary, std::as_bytes(std::span(contents.data(), contents.size())),
                                    TemporaryMode::kTruncate);
  if (!failure) return true;
  const std::string_view step = failure->step == "fsync" ? "sync" : failure->step;
  return make_error(ErrorCode::kIo, name + ": cannot " + std::string(step) + " " + temporary + ": " +
                                        std::generic_category().message(failure->error));
}

}  // namespace chihat
