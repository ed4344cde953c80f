#pragma once
// Command-line parsing shared by the benchmark programs (CLI11): one call that parses argv and
// tells main whether to go on. --help prints CLI11's usage and exits 0; every usage error (an
// unknown flag, a missing or malformed value, a value out of its range) prints the reason and
// exits 2, as the hand-written loops these replace did. Header-only; call from main's thread.

#include <CLI/CLI.hpp>

#include <optional>

namespace chihat::bench {

inline constexpr int kExitUsage = 2;

// nullopt when argv parsed and the program should run; else the status main should return.
inline std::optional<int> parse_command_line(CLI::App& app, int argc, char** argv) {
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    // CLI11 reports --help as an "error" with status 0; any other status is a usage error.
    return app.exit(e) == 0 ? 0 : kExitUsage;
  }
  return std::nullopt;
}

}  // namespace chihat::bench
