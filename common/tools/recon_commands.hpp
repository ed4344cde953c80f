#pragma once
// The chihat tool's level-of-detail commands: bands, reconstruct, filter, transfer
// (docs/reconstruction.md). chihat.cpp registers them on its CLI11 app and runs the chosen one.

#include <CLI/CLI.hpp>

#include <memory>

namespace chihat::tool {

struct ReconCommands;

// Adds the subcommands to `app`; the returned state holds their parsed options.
std::shared_ptr<ReconCommands> add_recon_commands(CLI::App& app);

// After app.parse: the exit code of the chosen command, or -1 when none of these was chosen.
int run_recon_commands(const ReconCommands& commands);

}  // namespace chihat::tool
