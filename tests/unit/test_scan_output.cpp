// recoverInterruptedScans: the start-up pass that closes the scans a killed daemon left open.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include <yaml-cpp/yaml.h>

#include "core/io/result_io.h"
#include "daemon/scan_output.h"
#include "tests/unit/temp_dir.h"

namespace fs = std::filesystem;

namespace {

void put(const fs::path &p, const std::string &text) {
  fs::create_directories(p.parent_path());
  std::ofstream(p) << text;
}

std::string slurp(const fs::path &p) {
  std::ifstream in(p);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

} // namespace

TEST(RecoverInterruptedScans, ClosesUnfinishedScansAsFailedAndLeavesFinishedOnes) {
  ici::test::TempDir tmp("icid_recover");
  const fs::path root = tmp.path();
  // A finished scan, an interrupted one with its marker, one of a daemon without markers (tiles only),
  // and a directory that is no scan at all.
  put(root / "A" / "scan.json", R"({"status":"ok"})" "\n");
  put(root / "A" / "result.yaml", "status: ok\n");
  put(root / "B" / ici::kScanRunningMarker,
      R"({"format":"icid-scan/1","scan_id":"B","part_id":7,"status":"running","recipe":{"index":1,"name":"low"},"started_at":"2026-01-01T00:00:00.000Z"})");
  put(root / "B" / "tiles" / "r00000_c000" / "height.tiff", "partial");
  put(root / "B" / "tiles" / "r00000_c001" / ".height.tiff.tmp.99.1", "torn");
  fs::create_directories(root / "C" / "tiles");
  fs::create_directories(root / "D");

  const auto closed = ici::recoverInterruptedScans(root);
  EXPECT_EQ(closed, (std::vector<std::string>{"B", "C"}));

  EXPECT_EQ(slurp(root / "A" / "scan.json"), R"({"status":"ok"})" "\n");
  EXPECT_EQ(slurp(root / "A" / "result.yaml"), "status: ok\n");
  EXPECT_TRUE(fs::is_empty(root / "D"));

  const YAML::Node b = YAML::LoadFile((root / "B" / "scan.json").string());
  EXPECT_EQ(b["status"].as<std::string>(), "failed");
  EXPECT_EQ(b["scan_id"].as<std::string>(), "B");
  EXPECT_EQ(b["part_id"].as<int>(), 7);
  EXPECT_EQ(b["recipe"]["name"].as<std::string>(), "low");
  EXPECT_EQ(b["fault"]["code"].as<int>(), 12);
  EXPECT_EQ(b["fault"]["name"].as<std::string>(), "interrupted");
  EXPECT_EQ(b["fault"]["message"].as<std::string>(), "interrupted: the daemon stopped during the scan");
  EXPECT_EQ(b["verdict"]["result"].as<std::string>(), "fail");
  EXPECT_EQ(b["started_at"].as<std::string>(), "2026-01-01T00:00:00.000Z");
  const ici::Result rb = ici::readResult(root / "B");
  EXPECT_EQ(rb.status, "failed");
  EXPECT_EQ(rb.failure, "interrupted: the daemon stopped during the scan");
  EXPECT_FALSE(fs::exists(root / "B" / ici::kScanRunningMarker));
  EXPECT_FALSE(fs::exists(root / "B" / "tiles" / "r00000_c001" / ".height.tiff.tmp.99.1"));

  const YAML::Node c = YAML::LoadFile((root / "C" / "scan.json").string());
  EXPECT_EQ(c["status"].as<std::string>(), "failed");
  EXPECT_EQ(c["part_id"].as<int>(), 0); // no marker: the ids are lost, the scan is still closed

  // Closed once: a second start-up finds nothing to do.
  EXPECT_TRUE(ici::recoverInterruptedScans(root).empty());
  EXPECT_TRUE(ici::recoverInterruptedScans(root / "missing").empty());
}

TEST(RecoverInterruptedScans, ATornMarkerStillClosesTheScan) {
  ici::test::TempDir tmp("icid_recover");
  put(tmp.path() / "E" / ici::kScanRunningMarker, "{\"scan_id\": \"E\", \"part_");
  EXPECT_EQ(ici::recoverInterruptedScans(tmp.path()), (std::vector<std::string>{"E"}));
  EXPECT_EQ(ici::readResult(tmp.path() / "E").status, "failed");
}
