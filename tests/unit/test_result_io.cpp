// Result directories (core/io/result_io, DESIGN §3): round trips, stale files, malformed result.yaml.

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>

#include "core/io/result_io.h"
#include "core/io/scan_io.h"

#include "tests/unit/temp_dir.h"

namespace {

using namespace ici;
namespace fs = std::filesystem;

class TempDir : public ici::test::TempDir {
public:
  TempDir() : ici::test::TempDir("ici_result_io") {}
};

Result sampleResult() {
  Result r;
  r.grid = {-1.25, 3.0 + 1e-12, 0.011, 7, 5};
  r.height = cv::Mat(5, 7, CV_32FC1);
  cv::randu(r.height, -0.5, 0.5);
  r.height.at<float>(2, 3) = NAN;
  r.confidence = cv::Mat(5, 7, CV_32FC1);
  cv::randu(r.confidence, 0.0, 1.0);
  r.texture = cv::Mat(5, 7, CV_8UC1);
  cv::randu(r.texture, 0, 256);
  r.normals = cv::Mat(5, 7, CV_32FC3, cv::Scalar(0.1f, 0.2f, 0.97f));
  for (const char *name : {"C1", "C2"}) {
    LightPlanes lp{name, r.height.clone(), r.confidence.clone()};
    lp.height += cv::Scalar(name[1] == '1' ? 0.01 : 0.02);
    r.lights.push_back(lp);
  }
  r.summary = {{"coverage", "0.93"}, {"note", "two words: \"quoted\""}, {"frames", "120"}};
  return r;
}

bool sameFloats(const cv::Mat &a, const cv::Mat &b) {
  if (a.size() != b.size() || a.type() != b.type())
    return false;
  const size_t n = a.total() * a.channels();
  const auto *pa = a.ptr<float>();
  const auto *pb = b.ptr<float>();
  for (size_t i = 0; i < n; ++i) {
    if (std::isnan(pa[i]) != std::isnan(pb[i]))
      return false;
    if (!std::isnan(pa[i]) && pa[i] != pb[i])
      return false;
  }
  return true;
}

TEST(ResultIo, RoundTripKeepsEverythingBitExact) {
  TempDir tmp;
  const Result r = sampleResult();
  writeResult(tmp.path(), r);
  const Result b = readResult(tmp.path());
  EXPECT_EQ(b.grid.x0Mm, r.grid.x0Mm);
  EXPECT_EQ(b.grid.y0Mm, r.grid.y0Mm);
  EXPECT_EQ(b.grid.pitchMm, r.grid.pitchMm);
  EXPECT_EQ(b.grid.width, 7);
  EXPECT_EQ(b.grid.height, 5);
  EXPECT_EQ(b.status, "ok");
  EXPECT_TRUE(sameFloats(b.height, r.height));
  EXPECT_TRUE(std::isnan(b.height.at<float>(2, 3)));
  EXPECT_TRUE(sameFloats(b.confidence, r.confidence));
  EXPECT_EQ(cv::norm(b.texture, r.texture, cv::NORM_INF), 0.0);
  ASSERT_EQ(b.normals.type(), CV_32FC3);
  EXPECT_TRUE(sameFloats(b.normals, r.normals)); // channel order survives (nx, ny, nz)
  EXPECT_FLOAT_EQ(b.normals.at<cv::Vec3f>(0, 0)[0], 0.1f);
  ASSERT_EQ(b.lights.size(), 2u);
  EXPECT_EQ(b.lights[1].name, "C2");
  EXPECT_TRUE(sameFloats(b.lights[1].height, r.lights[1].height));
  EXPECT_TRUE(sameFloats(b.lights[0].confidence, r.lights[0].confidence));
  EXPECT_EQ(b.summary, r.summary);
  EXPECT_TRUE(fs::exists(tmp.path() / "lights/height_C1.tiff"));
  EXPECT_TRUE(fs::exists(tmp.path() / "lights/confidence_C2.tiff"));
}

// A whole scan's result (here 4 lights on a 1200 × 1000 grid: 62 MB of rasters) is encoded and written on
// two threads: it reads back the same, and a raster that cannot take its name fails the write, names the
// file, leaves no temporary file and no result.yaml (the directory is not complete).
TEST(ResultIo, ALargeResultWrittenOnTwoThreadsRoundTripsAndAFailedRasterFailsIt) {
  TempDir tmp;
  Result r;
  r.grid = {0.0, 0.0, 0.02, 1200, 1000};
  r.height = cv::Mat(1000, 1200, CV_32FC1);
  cv::randu(r.height, -0.5, 0.5);
  r.confidence = cv::Mat(1000, 1200, CV_32FC1);
  cv::randu(r.confidence, 0.0, 1.0);
  r.texture = cv::Mat(1000, 1200, CV_8UC1);
  cv::randu(r.texture, 0, 256);
  r.normals = cv::Mat(1000, 1200, CV_32FC3, cv::Scalar(0.1f, 0.2f, 0.97f));
  for (const char *name : {"C1", "C2", "C3", "C4"}) {
    LightPlanes lp{name, r.height + cv::Scalar(0.001 * (name[1] - '0')), r.confidence.clone()};
    r.lights.push_back(lp);
  }
  writeResult(tmp.path() / "a", r);
  const Result b = readResult(tmp.path() / "a");
  EXPECT_TRUE(sameFloats(b.height, r.height));
  EXPECT_TRUE(sameFloats(b.confidence, r.confidence));
  EXPECT_TRUE(sameFloats(b.normals, r.normals));
  EXPECT_EQ(cv::norm(b.texture, r.texture, cv::NORM_INF), 0.0);
  ASSERT_EQ(b.lights.size(), 4u);
  for (size_t i = 0; i < 4; ++i) {
    EXPECT_EQ(b.lights[i].name, r.lights[i].name);
    EXPECT_TRUE(sameFloats(b.lights[i].height, r.lights[i].height)) << r.lights[i].name;
    EXPECT_TRUE(sameFloats(b.lights[i].confidence, r.lights[i].confidence)) << r.lights[i].name;
  }

  // A directory where one light's raster must go: its rename fails at commit (on the helper's share or on
  // this thread's, whichever holds it).
  for (const char *blocked : {"height.tiff", "lights/confidence_C3.tiff"}) {
    const fs::path out = tmp.path() / ("b_" + std::string(blocked).substr(0, 6));
    fs::create_directories(out / blocked / "x");
    try {
      writeResult(out, r);
      ADD_FAILURE() << "writing over the directory " << blocked << " succeeded";
    } catch (const std::runtime_error &e) {
      EXPECT_NE(std::string(e.what()).find(blocked), std::string::npos) << e.what();
    }
    EXPECT_FALSE(fs::exists(out / "result.yaml")) << blocked;
    for (const auto &f : fs::recursive_directory_iterator(out))
      EXPECT_EQ(f.path().filename().string().find(".tmp."), std::string::npos) << f.path();
  }
}

// What a Python user reads result.yaml with (PyYAML, YAML 1.1) must see numbers as numbers: a float
// without a '.' (7e-04) is a string to it, and a list written as a quoted string stays a string.
TEST(ResultIo, PyYamlReadsNumbersAsNumbersAndListsAsLists) {
  TempDir tmp;
  Result r = sampleResult();
  r.grid.pitchMm = 0.0007; // the shortest text is 7e-04
  r.summary = {{"tgv_gap_median", "7e-05"},
               {"coverage", "0.93"},
               {"frames", "120"},
               {"baselines_frames", "[1, 2, 4, 8]"},
               {"search_height_range_mm", "[-0.0512, 1e-05]"},
               {"recipe", "default"},
               {"not_a_list", "[a, 2]"},
               {"height_min_mm", "nan"},
               {"height_max_mm", "-inf"}};
  writeResult(tmp.path() / "r", r);
  const std::string py =
      "import sys, yaml\n"
      "d = yaml.safe_load(open(sys.argv[1]))\n"
      "s = d['summary']\n"
      "print(type(d['grid']['pitch_mm']).__name__, d['grid']['pitch_mm'], type(s['tgv_gap_median']).__name__,\n"
      "      type(s['coverage']).__name__, type(s['frames']).__name__, s['baselines_frames'],\n"
      "      s['search_height_range_mm'], type(s['recipe']).__name__, type(s['not_a_list']).__name__,\n"
      "      s['height_min_mm'], s['height_max_mm'])\n";
  const fs::path script = tmp.path() / "read.py";
  std::ofstream(script) << py;
  const std::string cmd = "/usr/bin/python3 " + script.string() + " " + (tmp.path() / "r" / "result.yaml").string();
  FILE *pipe = popen(cmd.c_str(), "r");
  ASSERT_NE(pipe, nullptr);
  char buf[512] = {};
  const size_t n = fread(buf, 1, sizeof buf - 1, pipe);
  ASSERT_EQ(pclose(pipe), 0) << "python3 with PyYAML (python3-yaml) failed: " << std::string(buf, n);
  EXPECT_EQ(std::string(buf, n), "float 0.0007 float float int [1, 2, 4, 8] [-0.0512, 1e-05] str str None None\n");
  // And the C++ reader reads back what was written.
  const Result back = readResult(tmp.path() / "r");
  EXPECT_EQ(back.grid.pitchMm, 0.0007);
  EXPECT_EQ(back.summary.at("baselines_frames"), "[1, 2, 4, 8]");
  EXPECT_EQ(back.summary.at("search_height_range_mm"), "[-0.0512, 1.0e-05]");
  EXPECT_EQ(back.summary.at("tgv_gap_median"), "7.0e-05");
  EXPECT_EQ(back.summary.at("not_a_list"), "[a, 2]");
  EXPECT_EQ(back.summary.at("height_min_mm"), "nan"); // null: a number that is not finite
  EXPECT_EQ(back.summary.at("height_max_mm"), "nan");
}

TEST(ResultIo, RewriteRemovesStaleFilesAndFailedNeedsNoRasters) {
  TempDir tmp;
  writeResult(tmp.path(), sampleResult());
  Result r = sampleResult();
  r.normals.release();
  r.lights.pop_back();
  writeResult(tmp.path(), r);
  EXPECT_FALSE(fs::exists(tmp.path() / "normals.tiff"));
  EXPECT_FALSE(fs::exists(tmp.path() / "lights/height_C2.tiff"));
  const Result b = readResult(tmp.path());
  EXPECT_TRUE(b.normals.empty());
  EXPECT_EQ(b.lights.size(), 1u);

  Result failed;
  failed.grid = {0, 0, 0.01, 10, 10};
  failed.status = "failed";
  failed.failure = "camera vanished: frame 12";
  writeResult(tmp.path() / "f", failed);
  const Result fb = readResult(tmp.path() / "f");
  EXPECT_EQ(fb.status, "failed");
  EXPECT_EQ(fb.failure, failed.failure);
  EXPECT_TRUE(fb.height.empty());
}

TEST(ResultIo, RejectsInconsistentInput) {
  TempDir tmp;
  Result r = sampleResult();
  r.confidence = cv::Mat(4, 7, CV_32FC1, cv::Scalar(0));
  EXPECT_THROW(writeResult(tmp.path(), r), std::invalid_argument);
  r = sampleResult();
  r.grid.pitchMm = 0;
  EXPECT_THROW(writeResult(tmp.path(), r), std::invalid_argument);

  writeResult(tmp.path(), sampleResult());
  // A raster that disagrees with the grid of result.yaml.
  writeImageAtomic(tmp.path() / "height.tiff", cv::Mat(5, 6, CV_32FC1, cv::Scalar(0)));
  try {
    (void)readResult(tmp.path());
    ADD_FAILURE() << "no FormatError";
  } catch (const FormatError &e) {
    EXPECT_NE(std::string(e.what()).find("height.tiff"), std::string::npos) << e.what();
  }
}

TEST(ResultIo, MalformedYamlNamesLineAndField) {
  const std::string good = "status: ok\ngrid: {origin_mm: [0, 0], pitch_mm: 0.01, size: [4, 3]}\n";
  EXPECT_EQ(parseResultYaml(good, "result.yaml").grid.width, 4);
  auto msg = [](const std::string &text) {
    try {
      (void)parseResultYaml(text, "result.yaml");
    } catch (const FormatError &e) {
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_NE(
      msg("status: ok\ngrid: {origin_mm: [0, 0], pitch_mm: -1, size: [4, 3]}\n").find("result.yaml:2: grid.pitch_mm:"),
      std::string::npos);
  EXPECT_NE(msg("status: meh\n").find("result.yaml:1: status:"), std::string::npos);
  EXPECT_NE(msg("status: ok\n").find("grid: missing"), std::string::npos);
  EXPECT_NE(msg("grid: {origin_mm: [0], pitch_mm: 1, size: [4, 3]}\n").find("grid.origin_mm"), std::string::npos);
}

TEST(ResultIo, MissingDirectoryIsAFormatError) {
  TempDir tmp;
  EXPECT_THROW((void)readResult(tmp.path() / "nope"), FormatError);
}

} // namespace
