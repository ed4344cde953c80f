#pragma once
// Atomic file replacement: readers see either the old file or the complete new one, never a
// partial write. Used for meshes and band files written by the tools (the coefficient cache
// has its own variant with a checksummed header). Thread safety: concurrent writers of the same
// path from one process race on the temporary name (path.tmp.PID); distinct paths are safe.

#include <filesystem>
#include <string_view>

#include "chihat/base/result.hpp"

namespace chihat {

// Writes `contents` to path.tmp.PID in the same directory, fsyncs it, renames it over `path`
// and fsyncs the directory. kIo naming the file and the failing step otherwise (the temporary is
// removed). O(size).
Result<bool> write_file_atomically(const std::filesystem::path& path, std::string_view contents);

}  // namespace chihat
