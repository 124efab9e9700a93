#pragma once
// A per-test scratch directory, removed with everything in it when the test ends.

#include <unistd.h>

#include <filesystem>
#include <string>

#include <gtest/gtest.h>

namespace ici::test {

class TempDir {
public:
  explicit TempDir(const std::string &prefix) {
    static int n = 0; // several TempDirs in one test get distinct paths
    path_ = std::filesystem::temp_directory_path() /
            (prefix + "_" + std::to_string(::getpid()) + "_" + std::to_string(n++) + "_" +
             ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::remove_all(path_);
    std::filesystem::create_directories(path_);
  }
  ~TempDir() { std::filesystem::remove_all(path_); }
  TempDir(const TempDir &) = delete;
  TempDir &operator=(const TempDir &) = delete;
  [[nodiscard]] const std::filesystem::path &path() const { return path_; }

private:
  std::filesystem::path path_;
};

} // namespace ici::test
