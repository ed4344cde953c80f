#pragma once
// Reading a whole file that must be a regular file, from a name that may be hostile: opened
// O_RDONLY | O_NONBLOCK | O_CLOEXEC (a FIFO or device under the name neither blocks the caller
// waiting for a writer nor is read), checked with fstat on what was opened (no stat-then-open
// race), and refused by the caller's rule from its size and mode before anything is allocated.
// Units: bytes. Thread safety: a free function without shared state. Complexity: O(file size).

#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>

#include "chihat/base/result.hpp"

namespace chihat {

// `check(size, mode)` may refuse the opened file (mode: st_mode's permission bits, 07777).
// Errors: kIo naming `name` (cannot open, not a regular file, cannot read), or check's error.
// A file that shrinks while it is read gives what was read.
Result<std::string> read_regular_file(const std::filesystem::path& path, const std::string& name,
                                      const std::function<std::optional<Error>(std::uint64_t size, unsigned mode)>& check);

}  // namespace chihat
