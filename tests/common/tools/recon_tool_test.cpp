// chihat bands / reconstruct / filter / transfer, run as a separate process.
#include <gtest/gtest.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <unistd.h>

#include "chihat/bands/band_file.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "support/test_support.hpp"

namespace chihat {
namespace {

std::string ref(const char* name) { return (test::data_dir() / "reference" / name).string(); }

std::string temp(const std::string& name) {
  return (std::filesystem::temp_directory_path() / ("chihat_recon_tool_" + std::to_string(::getpid()) + "_" + name))
      .string();
}

// The number after `key` on its line of `out`, or NaN.
double figure(const std::string& out, const std::string& key) {
  const std::size_t at = out.find(key);
  if (at == std::string::npos) return std::nan("");
  return std::atof(out.c_str() + at + key.size());
}

TEST(ReconstructionTool, HelpOnEveryCommand) {
  for (const char* args : {"bands --help", "reconstruct --help", "filter --help", "transfer --help"}) {
    const test::ToolRun r = test::run_tool(args);
    EXPECT_EQ(r.status, 0) << args;
    EXPECT_NE(r.out.find("Usage"), std::string::npos) << r.out;
  }
  EXPECT_NE(test::run_tool("--help").out.find("reconstruct"), std::string::npos);
}

TEST(ReconstructionTool, BandsThenReconstructWithComparison) {
  const std::string file = temp("sphere.chb"), out = temp("sphere.ply");
  const test::ToolRun bands = test::run_tool("bands " + ref("icosphere2.off") + " --to 10 -o " + file);
  ASSERT_EQ(bands.status, 0) << bands.out;
  EXPECT_NE(bands.out.find("chihat: band 10/10:"), std::string::npos) << bands.out;  // progress per band
  auto loaded = load_bands(file);
  ASSERT_TRUE(loaded.ok()) << loaded.error().message;
  EXPECT_EQ(loaded->max_band(), 10);

  const test::ToolRun r = test::run_tool("reconstruct --bands-file " + file + " --band 10 -o " + out + " --compare " +
                             ref("icosphere2.off"));
  ASSERT_EQ(r.status, 0) << r.out;
  EXPECT_LT(figure(r.out, "hausdorff"), 0.006) << r.out;
  EXPECT_LT(figure(r.out, "chamfer"), 0.002) << r.out;
  EXPECT_NE(r.out.find("volume error"), std::string::npos);
  auto mesh = load_solid(out);
  ASSERT_TRUE(mesh.ok()) << mesh.error().message;
  EXPECT_FALSE(mesh->report.flipped);

  // A band the file does not hold.
  const test::ToolRun high = test::run_tool("reconstruct --bands-file " + file + " --band 11 -o " + out);
  EXPECT_EQ(high.status, 1);
  EXPECT_NE(high.out.find(file + ": holds bands 0..10"), std::string::npos) << high.out;
  // A damaged file.
  {
    std::fstream f(file, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(200);
    f.put('\x55');
  }
  const test::ToolRun damaged = test::run_tool("reconstruct --bands-file " + file + " --band 4 -o " + out);
  EXPECT_EQ(damaged.status, 1);
  EXPECT_NE(damaged.out.find(file + ": checksum mismatch"), std::string::npos) << damaged.out;
  std::filesystem::remove(file);
  std::filesystem::remove(out);
}

TEST(ReconstructionTool, ReconstructAndFilterFromAMesh) {
  const std::string out = temp("torus.obj");
  const test::ToolRun r = test::run_tool("reconstruct " + ref("torus-32x16.off") + " --band 8 --window gaussian -o " + out);
  ASSERT_EQ(r.status, 0) << r.out;
  EXPECT_NE(r.out.find("window gaussian"), std::string::npos) << r.out;
  EXPECT_TRUE(load_solid(out).ok());
  const test::ToolRun f = test::run_tool("filter " + ref("torus-32x16.off") + " --cutoff 8 -o " + out);
  ASSERT_EQ(f.status, 0) << f.out;
  EXPECT_LT(figure(f.out, "hausdorff"), 0.02) << f.out;  // filter compares with its input
  auto filtered = load_solid(out);
  ASSERT_TRUE(filtered.ok());
  EXPECT_EQ(filtered->report.genus, 1);
  std::filesystem::remove(out);
}

TEST(ReconstructionTool, Transfer) {
  const std::string out = temp("transfer.ply");
  const test::ToolRun r = test::run_tool("transfer --source " + ref("knight-1k.ply") + " --target " + ref("icosphere2.off") +
                             " --from-band 4 --to-band 8 --gain 1.5 -o " + out);
  ASSERT_EQ(r.status, 0) << r.out;
  EXPECT_NE(r.out.find("placement fit"), std::string::npos) << r.out;
  EXPECT_TRUE(load_solid(out).ok());
  const test::ToolRun as_given = test::run_tool("transfer --source " + ref("unit-cube.off") + " --target " +
                                    ref("icosphere2.off") + " --from-band 2 --to-band 4 --placement as-given -o " + out);
  EXPECT_EQ(as_given.status, 1) << as_given.out;  // the cube lies outside the sphere's period cube
  EXPECT_NE(as_given.out.find("period cube"), std::string::npos) << as_given.out;
  std::filesystem::remove(out);
}

TEST(ReconstructionTool, UsageAndInputErrors) {
  const std::string out = temp("x.ply");
  struct Case {
    std::string args;
    int status;
    std::string says;
  };
  const Case cases[] = {
      {"reconstruct --band 4 -o " + out, 2, "either MESH or --bands-file"},
      {"reconstruct " + ref("unit-cube.off") + " --band 4 -o " + temp("x.stl"), 2, "must end in .ply or .obj"},
      {"reconstruct " + ref("unit-cube.off") + " --band 4 --window hann -o " + out, 2, "unknown window 'hann'"},
      {"reconstruct " + ref("unit-cube.off") + " --band 4 --grid 9 -o " + out, 2, "must be even"},
      {"reconstruct /nonexistent.off --band 4 -o " + out, 1, "/nonexistent.off"},
      {"reconstruct " + ref("plate-holes-1k.ply") + " --band 3 -o " + out, 1, "is empty"},
      {"bands /nonexistent.off --to 3 -o " + temp("x.chb"), 1, "/nonexistent.off"},
      {"bands " + ref("unit-cube.off") + " --to 3 --encoding int8 -o " + temp("x.chb"), 2, "int8"},
      {"bands " + ref("unit-cube.off") + " --to 3 -o /nonexistent/dir/x.chb", 1, "/nonexistent/dir/x.chb"},
      {"transfer --source " + ref("unit-cube.off") + " --target " + ref("unit-cube.off") +
           " --from-band 5 --to-band 3 -o " + out,
       2, "below --from-band"},
      {"transfer --source " + ref("unit-cube.off") + " --target " + ref("unit-cube.off") +
           " --from-band 1 --placement stretch -o " + out,
       2, "unknown placement"},
      // CLI11's own parse errors exit with CLI11's codes (106 here), as for the other commands.
      {"filter " + ref("unit-cube.off") + " --cutoff 4", -2, "--output"},
  };
  for (const Case& c : cases) {
    const test::ToolRun r = test::run_tool(c.args);
    if (c.status > 0) {
      EXPECT_EQ(r.status, c.status) << c.args << "\n" << r.out;
    } else {
      EXPECT_GT(r.status, 1) << c.args << "\n" << r.out;
    }
    EXPECT_NE(r.out.find(c.says), std::string::npos) << c.args << "\n" << r.out;
  }
  EXPECT_FALSE(std::filesystem::exists(out));
}

}  // namespace
}  // namespace chihat
