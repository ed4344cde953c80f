// Safe whole-file reads (regular_file.hpp).
#include "chihat/base/regular_file.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

namespace chihat {

Result<std::string> read_regular_file(const std::filesystem::path& path, const std::string& name,
                                      const std::function<std::optional<Error>(std::uint64_t size, unsigned mode)>& check) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NONBLOCK);
  if (fd < 0) return make_error(ErrorCode::kIo, name + ": cannot open: " + std::strerror(errno));
  struct Closer {
    int fd;
    ~Closer() { ::close(fd); }
  } closer{fd};
  struct stat st {};
  if (::fstat(fd, &st) != 0) return make_error(ErrorCode::kIo, name + ": cannot read: " + std::strerror(errno));
  if (!S_ISREG(st.st_mode)) return make_error(ErrorCode::kIo, name + ": not a regular file");
  const auto size = static_cast<std::uint64_t>(st.st_size);
  if (std::optional<Error> refused = check(size, static_cast<unsigned>(st.st_mode & 07777))) return *refused;
  std::string bytes(static_cast<std::size_t>(size), '\0');
  std::size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::read(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) return make_error(ErrorCode::kIo, name + ": cannot read: " + std::strerror(errno));
    if (n == 0) break;
    done += static_cast<std::size_t>(n);
  }
  bytes.resize(done);
  return bytes;
}

}  // namespace chihat
