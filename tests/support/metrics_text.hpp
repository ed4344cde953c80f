#pragma once
// Reading the server's /metrics (Prometheus text exposition) in tests. Pure; O(text length).

#include <optional>
#include <sstream>
#include <string>

namespace chihat::test {

// The value of an unlabelled metric ("name value" on a line of its own); nullopt when absent.
inline std::optional<double> metric(const std::string& text, const std::string& name) {
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) {
    if (line.rfind(name + " ", 0) == 0) return std::stod(line.substr(name.size() + 1));
  }
  return std::nullopt;
}

}  // namespace chihat::test
