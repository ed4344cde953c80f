// The chihat command-line tool, run as a separate process.
#include <gtest/gtest.h>

#include <array>
#include <cstdio>
#include <fstream>
#include <memory>
#include <string>

#include "support/test_support.hpp"

namespace chihat {
namespace {

std::string cube() { return (test::data_dir() / "reference" / "unit-cube.off").string(); }

TEST(Tool, HelpOnEveryCommand) {
  for (const char* args : {"--help", "info --help", "eval --help"}) {
    const test::ToolRun r = test::run_tool(args);
    EXPECT_EQ(r.status, 0) << args;
    EXPECT_NE(r.out.find("Usage"), std::string::npos) << r.out;
  }
}

TEST(Tool, EvalPrintsSeventeenDigitsInInputOrder) {
  const test::ToolRun r = test::run_tool("eval " + cube() + " --omega \"0.5 0 0\" --omega \"0 0 0\"");
  ASSERT_EQ(r.status, 0) << r.out;
  double wx, wy, wz, re, im;
  ASSERT_EQ(std::sscanf(r.out.c_str(), "%lf %lf %lf %lf %lf", &wx, &wy, &wz, &re, &im), 5) << r.out;
  EXPECT_EQ(wx, 0.5);
  EXPECT_NEAR(im, -2 / 3.14159265358979323846, 1e-16);
  const std::size_t second = r.out.find('\n') + 1;
  EXPECT_EQ(r.out.substr(second), "0 0 0 1 0\n");
}

TEST(Tool, EvalReadsAFrequencyFile) {
  const auto path = std::filesystem::temp_directory_path() / "chihat_tool_test_w.txt";
  {
    std::ofstream f(path);
    f << "# comment\n\n1e-9 0 0\n  0.25 0.5 -1\n";
  }
  const test::ToolRun r = test::run_tool("eval " + cube() + " --omega-file " + path.string());
  ASSERT_EQ(r.status, 0) << r.out;
  EXPECT_EQ(std::count(r.out.begin(), r.out.end(), '\n'), 2);
  EXPECT_EQ(r.out.find("1.0000000000000001e-09 0 0 "), 0u) << r.out;
  EXPECT_EQ(r.out.find("0.25 0.5 -1 "), r.out.find('\n') + 1) << r.out;
  std::ofstream(path) << "1 2\n";
  const test::ToolRun bad = test::run_tool("eval " + cube() + " --omega-file " + path.string());
  EXPECT_EQ(bad.status, 1);
  EXPECT_NE(bad.out.find("line 1"), std::string::npos) << bad.out;
  std::filesystem::remove(path);
}

TEST(Tool, InfoReportsTheSolid) {
  const test::ToolRun r = test::run_tool("info " + (test::data_dir() / "reference" / "torus-32x16.off").string());
  ASSERT_EQ(r.status, 0) << r.out;
  EXPECT_NE(r.out.find("triangles   1024"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("genus       1"), std::string::npos) << r.out;
  const test::ToolRun j = test::run_tool("info --json " + cube());
  EXPECT_NE(j.out.find("\"volume\":1,"), std::string::npos) << j.out;
}

TEST(Tool, InvalidInputGivesOneLineAndExitOne) {
  const auto path = std::filesystem::temp_directory_path() / "chihat_tool_test_open.off";
  std::ofstream(path) << "OFF\n4 1 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n";
  const test::ToolRun r = test::run_tool("info " + path.string());
  EXPECT_EQ(r.status, 1);
  EXPECT_EQ(std::count(r.out.begin(), r.out.end(), '\n'), 1) << r.out;
  EXPECT_NE(r.out.find(path.filename().string()), std::string::npos) << r.out;
  std::filesystem::remove(path);
  const test::ToolRun missing = test::run_tool("eval /nonexistent/x.off --omega \"0 0 0\"");
  EXPECT_EQ(missing.status, 1);
  const test::ToolRun usage = test::run_tool("eval " + cube() + " --omega \"1 x 2\"");
  EXPECT_EQ(usage.status, 2);
  EXPECT_NE(usage.out.find("'x'"), std::string::npos) << usage.out;
}

// The same cube listed twice is closed and oriented but counts its inside twice (issue 21): exit
// 1 with the reason, or a warning and exit 0 with --allow-overlaps.
TEST(Tool, InfoRefusesOverlappingShellsUnlessAllowed) {
  const auto path = std::filesystem::temp_directory_path() / "chihat_tool_test_twice.off";
  {
    std::ofstream out(path);
    out << "OFF\n16 24 0\n";
    for (int copy = 0; copy < 2; ++copy) out << "0 0 0\n1 0 0\n1 1 0\n0 1 0\n0 0 1\n1 0 1\n1 1 1\n0 1 1\n";
    const int faces[12][3] = {{0, 2, 1}, {0, 3, 2}, {4, 5, 6}, {4, 6, 7}, {0, 1, 5}, {0, 5, 4},
                              {1, 2, 6}, {1, 6, 5}, {2, 3, 7}, {2, 7, 6}, {3, 0, 4}, {3, 4, 7}};
    for (int copy = 0; copy < 2; ++copy) {
      for (const auto& f : faces) out << "3 " << f[0] + 8 * copy << ' ' << f[1] + 8 * copy << ' ' << f[2] + 8 * copy << "\n";
    }
  }
  const test::ToolRun r = test::run_tool("info " + path.string());
  EXPECT_EQ(r.status, 1) << r.out;
  EXPECT_NE(r.out.find("not a solid: shell"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("duplicate shell"), std::string::npos) << r.out;
  const test::ToolRun allowed = test::run_tool("info --allow-overlaps " + path.string());
  EXPECT_EQ(allowed.status, 0) << allowed.out;
  EXPECT_NE(allowed.out.find("warning"), std::string::npos) << allowed.out;
  std::filesystem::remove(path);
}

// CLI11 has its own exit codes (105, 106, 109, ...); the tool promises 2 for every usage error.
TEST(Tool, EveryUsageErrorExitsTwo) {
  for (const char* args : {"--no-such-flag", "info", "eval " /* missing MESH */, "frobnicate x",
                           "eval x.off --threads -3", "reconstruct --band"}) {
    const test::ToolRun r = test::run_tool(args);
    EXPECT_EQ(r.status, 2) << args << ": " << r.out;
    EXPECT_FALSE(r.out.empty()) << args;
  }
}

}  // namespace
}  // namespace chihat
