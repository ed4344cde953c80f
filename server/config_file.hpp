#pragma once
// The --config file reader of chihat-server: key = value lines (CLI11's own INI/TOML reader) or,
// when the first non-blank character is '{', a flat JSON object with the same keys as the long
// flags (parsed by nlohmann-json). CLI11 2.3 ships no JSON reader (its JSON support is an
// example program), so this ~40-line adapter between the two libraries is the whole of it.
// Thread safety: stateless. Complexity: O(file size).

#include <CLI/CLI.hpp>

#include <istream>
#include <vector>

namespace chihat::server {

class JsonOrKeyValueConfig : public CLI::ConfigBase {
 public:
  std::vector<CLI::ConfigItem> from_config(std::istream& input) const override;
};

}  // namespace chihat::server
