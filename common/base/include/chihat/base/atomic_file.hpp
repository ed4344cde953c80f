#pragma once
// Atomic file replacement: readers see either the old file or the complete new one, never a
// partial write, and once the call returns the new file survives a crash (file and directory
// fsync'd). Used for meshes and band files written by the tools and for the coefficient cache's
// band files. Thread safety: distinct temporaries are safe; write_file_atomically's temporary
// (path.tmp.PID) is shared by concurrent writers of the same path in one process.

#include <cstddef>
#include <filesystem>
#include <optional>
#include <span>
#include <string_view>

#include "chihat/base/result.hpp"

namespace chihat {

// Writes `contents` to path.tmp.PID in the same directory, fsyncs it, renames it over `path`
// and fsyncs the directory. kIo naming the file and the failing step otherwise (the temporary is
// removed). O(size).
Result<bool> write_file_atomically(const std::filesystem::path& path, std::string_view contents);

enum class TemporaryMode {
  kTruncate,   // the temporary may exist (a writer that died): it is truncated
  kExclusive,  // the temporary must not exist (O_EXCL): names chosen per writer
};

// The step of replace_file that failed ("create", "write", "fsync", "close" or "rename") and
// its errno.
struct ReplaceFileFailure {
  std::string_view step;
  int error = 0;
};

// The one implementation of the above: writes `bytes` to `temporary` (which must be in the
// directory of `path`), fsyncs it, renames it over `path` and fsyncs the directory (a failure of
// that last fsync leaves a correct file and is not reported). On failure the temporary is
// removed. O(size).
std::optional<ReplaceFileFailure> replace_file(const std::filesystem::path& path, const std::filesystem::path& temporary,
                                               std::span<const std::byte> bytes, TemporaryMode mode);

}  // namespace chihat
