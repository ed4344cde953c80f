#pragma once
// A fresh directory for one test: <system temp dir>/<prefix><random digits>, created empty and
// removed with everything in it when the object is destroyed. Owns the directory; not copyable;
// one object per thread.

#include <filesystem>
#include <random>
#include <string>
#include <system_error>

namespace chihat::test {

class TempDir {
 public:
  explicit TempDir(const std::string& prefix = "chihat-test-") {
    std::random_device rd;
    path_ = std::filesystem::temp_directory_path() / (prefix + std::to_string(rd()) + "-" + std::to_string(rd()));
    std::filesystem::remove_all(path_);
    std::filesystem::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;

  std::filesystem::path operator/(const std::string& name) const { return path_ / name; }
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

}  // namespace chihat::test
