#include "chihat/base/atomic_file.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <string>
#include <system_error>

namespace chihat {
namespace {

std::string errno_text(int error_number) { return std::generic_category().message(error_number); }

}  // namespace

Result<bool> write_file_atomically(const std::filesystem::path& path, std::string_view contents) {
  const std::string name = path.string();
  const std::string temporary = name + ".tmp." + std::to_string(::getpid());
  const int fd = ::open(temporary.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) return make_error(ErrorCode::kIo, name + ": cannot create " + temporary + ": " + errno_text(errno));
  const auto fail = [&](const char* what) -> Result<bool> {
    const int saved = errno;
    ::close(fd);
    ::unlink(temporary.c_str());
    return make_error(ErrorCode::kIo, name + ": " + what + " " + temporary + ": " + errno_text(saved));
  };
  for (std::size_t written = 0; written < contents.size();) {
    const ssize_t n = ::write(fd, contents.data() + written, contents.size() - written);
    if (n < 0) {
      if (errno == EINTR) continue;
      return fail("cannot write");
    }
    written += static_cast<std::size_t>(n);
  }
  if (::fsync(fd) != 0) return fail("cannot sync");
  if (::close(fd) != 0) {
    const int saved = errno;
    ::unlink(temporary.c_str());
    return make_error(ErrorCode::kIo, name + ": cannot close " + temporary + ": " + errno_text(saved));
  }
  if (::rename(temporary.c_str(), name.c_str()) != 0) {
    const int saved = errno;
    ::unlink(temporary.c_str());
    return make_error(ErrorCode::kIo, name + ": cannot rename " + temporary + ": " + errno_text(saved));
  }
  // Make the rename itself durable; failure here leaves a correct file, so it is not an error.
  std::filesystem::path directory = path.parent_path();
  if (directory.empty()) directory = ".";
  if (const int dir_fd = ::open(directory.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC); dir_fd >= 0) {
    ::fsync(dir_fd);
    ::close(dir_fd);
  }
  return true;
}

}  // namespace chihat
