// Point clouds of a result (core/io/cloud_export): PLY, PCD and CSV bodies cell by cell against a result
// of known values, the object grid's coordinates, --min-confidence, and the refusals (a failed result,
// missing rasters, an unknown extension) that leave no file behind. tests/integration/export_case.sh
// reads the same files with an independent reader (numpy).

#include <gtest/gtest.h>

#include <charconv>
#include <cmath>
#include <cstring>
#include <fstream>
#include <sstream>

#include "core/io/cloud_export.h"

#include "tests/unit/temp_dir.h"

namespace {

using namespace ici;
namespace fs = std::filesystem;

class TempDir : public ici::test::TempDir {
public:
  TempDir() : ici::test::TempDir("export_cloud") {}
};

// 4 x 3 cells at X0 = -1.5, Y0 = 2.25, q = 0.5. Unknown: (row 0, col 1) NaN height, (1, 2) confidence 0.
Result knownResult(bool texture = true, bool normals = true) {
  Result r;
  r.grid = {-1.5, 2.25, 0.5, 4, 3};
  r.height = cv::Mat(3, 4, CV_32FC1);
  r.confidence = cv::Mat(3, 4, CV_32FC1);
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 4; ++j) {
      r.height.at<float>(i, j) = 0.001f * static_cast<float>(10 * i + j) - 0.004f;
      r.confidence.at<float>(i, j) = 0.08f * static_cast<float>(i * 4 + j) + 0.05f; // 0.05 .. 0.93
    }
  r.height.at<float>(0, 1) = NAN;
  r.confidence.at<float>(1, 2) = 0.0f;
  if (texture) {
    r.texture = cv::Mat(3, 4, CV_8UC1);
    for (int i = 0; i < 12; ++i) r.texture.at<uint8_t>(i / 4, i % 4) = static_cast<uint8_t>(20 * i + 1);
  }
  if (normals) {
    r.normals = cv::Mat(3, 4, CV_32FC3);
    for (int i = 0; i < 12; ++i) r.normals.at<cv::Vec3f>(i / 4, i % 4) = {0.01f * i, -0.02f * i, 0.9f};
  }
  return r;
}

bool exportedCell(const Result &r, int i, int j, double minConf) {
  const float h = r.height.at<float>(i, j), c = r.confidence.at<float>(i, j);
  return std::isfinite(h) && c > 0.0f && c >= static_cast<float>(minConf);
}

// Splits "header\nend_header\n<body>" (PLY) or "...DATA binary\n<body>" (PCD).
std::pair<std::vector<std::string>, std::string> splitHeader(const std::string &file, const std::string &last) {
  std::vector<std::string> lines;
  size_t pos = 0;
  while (true) {
    const size_t nl = file.find('\n', pos);
    if (nl == std::string::npos) ADD_FAILURE() << "no " << last;
    if (nl == std::string::npos) return {lines, {}};
    lines.push_back(file.substr(pos, nl - pos));
    pos = nl + 1;
    if (lines.back() == last) return {lines, file.substr(pos)};
  }
}

float floatAt(const std::string &body, size_t offset) {
  float v = 0.0f;
  std::memcpy(&v, body.data() + offset, 4);
  return v;
}

std::string readFile(const fs::path &p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

TEST(CloudExport, PlyHoldsEveryExportedCellInGridCoordinates) {
  const Result r = knownResult();
  std::ostringstream out;
  EXPECT_EQ(writePly(out, r), 10u);
  const auto [header, body] = splitHeader(out.str(), "end_header");
  ASSERT_GE(header.size(), 3u);
  EXPECT_EQ(header[0], "ply");
  EXPECT_EQ(header[1], "format binary_little_endian 1.0");
  std::vector<std::string> props;
  for (const auto &l : header) {
    if (l.rfind("element vertex ", 0) == 0) {
      EXPECT_EQ(l, "element vertex 10");
    }
    if (l.rfind("property ", 0) == 0) props.push_back(l.substr(9));
  }
  const std::vector<std::string> expected = {"float x",         "float y",  "float z",  "float confidence",
                                             "uchar intensity", "float nx", "float ny", "float nz"};
  EXPECT_EQ(props, expected);
  constexpr size_t kVertex = 4 * 4 + 1 + 3 * 4;
  ASSERT_EQ(body.size(), 10 * kVertex);
  size_t v = 0;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 4; ++j) {
      if (!exportedCell(r, i, j, 0.0)) continue;
      const size_t o = v++ * kVertex;
      EXPECT_EQ(floatAt(body, o), static_cast<float>(-1.5 + 0.5 * j));
      EXPECT_EQ(floatAt(body, o + 4), static_cast<float>(2.25 + 0.5 * i));
      EXPECT_EQ(floatAt(body, o + 8), r.height.at<float>(i, j));
      EXPECT_EQ(floatAt(body, o + 12), r.confidence.at<float>(i, j));
      EXPECT_EQ(static_cast<uint8_t>(body[o + 16]), r.texture.at<uint8_t>(i, j));
      EXPECT_EQ(floatAt(body, o + 17), r.normals.at<cv::Vec3f>(i, j)[0]);
      EXPECT_EQ(floatAt(body, o + 25), r.normals.at<cv::Vec3f>(i, j)[2]);
    }
}

TEST(CloudExport, AbsentRastersAreOmittedFields) {
  std::ostringstream out;
  EXPECT_EQ(writePly(out, knownResult(false, false)), 10u);
  const auto [header, body] = splitHeader(out.str(), "end_header");
  for (const auto &l : header) {
    EXPECT_EQ(l.find("intensity"), std::string::npos) << l;
    EXPECT_EQ(l.find("nx"), std::string::npos) << l;
  }
  EXPECT_EQ(body.size(), 10u * 16u);
  std::ostringstream csv;
  writeCsv(csv, knownResult(false, true));
  EXPECT_EQ(csv.str().substr(0, csv.str().find('\n')), "x_mm,y_mm,z_mm,confidence,nx,ny,nz");
}

TEST(CloudExport, PcdIsOrganizedWithNanWhereNotExported) {
  const Result r = knownResult();
  CloudOptions o;
  o.minConfidence = 0.5;
  std::ostringstream out;
  const size_t n = writePcd(out, r, o);
  const auto [header, body] = splitHeader(out.str(), "DATA binary");
  auto field = [&, &h = header](const std::string &key) {
    for (const auto &l : h)
      if (l.rfind(key + " ", 0) == 0) return l.substr(key.size() + 1);
    return std::string("(missing)");
  };
  EXPECT_EQ(field("VERSION"), "0.7");
  EXPECT_EQ(field("FIELDS"), "x y z confidence intensity normal_x normal_y normal_z");
  EXPECT_EQ(field("TYPE"), "F F F F F F F F");
  EXPECT_EQ(field("WIDTH"), "4");
  EXPECT_EQ(field("HEIGHT"), "3");
  EXPECT_EQ(field("POINTS"), "12");
  ASSERT_EQ(body.size(), 12u * 8u * 4u);
  size_t known = 0;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 4; ++j) {
      const size_t at = static_cast<size_t>(i * 4 + j) * 32;
      if (!exportedCell(r, i, j, 0.5)) {
        for (int k = 0; k < 8; ++k) EXPECT_TRUE(std::isnan(floatAt(body, at + 4 * k))) << i << "," << j << " " << k;
        continue;
      }
      ++known;
      EXPECT_EQ(floatAt(body, at), static_cast<float>(-1.5 + 0.5 * j));
      EXPECT_EQ(floatAt(body, at + 4), static_cast<float>(2.25 + 0.5 * i));
      EXPECT_EQ(floatAt(body, at + 8), r.height.at<float>(i, j));
      EXPECT_EQ(floatAt(body, at + 16), static_cast<float>(r.texture.at<uint8_t>(i, j)));
    }
  EXPECT_EQ(n, known);
  EXPECT_EQ(known, 5u); // cells 7..11 (confidence 0.61 and up; cell 6 has confidence 0)
}

TEST(CloudExport, CsvReadsBackExactly) {
  const Result r = knownResult();
  CloudOptions o;
  o.minConfidence = 0.25;
  std::ostringstream out;
  const size_t n = writeCsv(out, r, o);
  EXPECT_EQ(n, countCloudPoints(r, o));
  std::istringstream in(out.str());
  std::string line;
  std::getline(in, line);
  EXPECT_EQ(line, "x_mm,y_mm,z_mm,confidence,intensity,nx,ny,nz");
  std::vector<std::vector<double>> rows;
  while (std::getline(in, line)) {
    std::vector<double> v;
    std::istringstream fields(line);
    std::string f;
    while (std::getline(fields, f, ',')) v.push_back(std::strtod(f.c_str(), nullptr));
    rows.push_back(v);
  }
  ASSERT_EQ(rows.size(), n);
  size_t k = 0;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 4; ++j) {
      if (!exportedCell(r, i, j, 0.25)) continue;
      const auto &v = rows[k++];
      ASSERT_EQ(v.size(), 8u);
      EXPECT_EQ(v[0], -1.5 + 0.5 * j);
      EXPECT_EQ(v[1], 2.25 + 0.5 * i);
      EXPECT_EQ(static_cast<float>(v[2]), r.height.at<float>(i, j));
      EXPECT_EQ(static_cast<float>(v[3]), r.confidence.at<float>(i, j));
      EXPECT_EQ(v[4], r.texture.at<uint8_t>(i, j));
      EXPECT_EQ(static_cast<float>(v[6]), r.normals.at<cv::Vec3f>(i, j)[1]);
    }
}

TEST(CloudExport, MinConfidenceFilters) {
  const Result r = knownResult();
  size_t last = countCloudPoints(r);
  EXPECT_EQ(last, 10u);
  for (double c : {0.1, 0.3, 0.6, 0.9, 1.0}) {
    CloudOptions o;
    o.minConfidence = c;
    size_t expected = 0;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 4; ++j) expected += exportedCell(r, i, j, c) ? 1 : 0;
    EXPECT_EQ(countCloudPoints(r, o), expected) << c;
    EXPECT_LE(expected, last);
    last = expected;
  }
  EXPECT_EQ(last, 0u);
  CloudOptions bad;
  bad.minConfidence = 1.5;
  EXPECT_THROW(countCloudPoints(r, bad), std::invalid_argument);
  bad.minConfidence = NAN;
  EXPECT_THROW(countCloudPoints(r, bad), std::invalid_argument);
}

TEST(CloudExport, RefusesAFailedOrPartialResultAndLeavesNoFile) {
  TempDir tmp;
  Result failed = knownResult();
  failed.status = "failed";
  failed.failure = "encoder stopped";
  try {
    exportCloud(tmp.path() / "a.ply", failed);
    FAIL() << "a failed result was exported";
  } catch (const std::invalid_argument &e) {
    EXPECT_NE(std::string(e.what()).find("failed"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("encoder stopped"), std::string::npos) << e.what();
  }
  Result partial = knownResult();
  partial.confidence = cv::Mat();
  EXPECT_THROW(exportCloud(tmp.path() / "b.pcd", partial), std::invalid_argument);
  Result wrongSize = knownResult();
  wrongSize.texture = cv::Mat(2, 4, CV_8UC1);
  EXPECT_THROW(exportCloud(tmp.path() / "c.csv", wrongSize), std::invalid_argument);
  EXPECT_THROW(exportCloud(tmp.path() / "d.xyz", knownResult()), std::invalid_argument);
  EXPECT_THROW(exportCloud(tmp.path() / "missing-dir" / "e.ply", knownResult()), std::runtime_error);
  EXPECT_TRUE(fs::is_empty(tmp.path())); // no output and no temporary left behind
}

TEST(CloudExport, ExportCloudWritesTheStreamsBytesAndNoTemporary) {
  TempDir tmp;
  const Result r = knownResult();
  for (const char *name : {"c.ply", "c.PCD", "c.csv"}) {
    const auto format = cloudFormatOf(name);
    ASSERT_TRUE(format) << name;
    std::ostringstream expected;
    writeCloud(expected, *format, r);
    EXPECT_EQ(exportCloud(tmp.path() / name, r), 10u);
    EXPECT_EQ(readFile(tmp.path() / name), expected.str()) << name;
  }
  size_t files = 0;
  for (const auto &e : fs::directory_iterator(tmp.path())) {
    EXPECT_NE(e.path().filename().string()[0], '.') << e.path();
    ++files;
  }
  EXPECT_EQ(files, 3u);
  EXPECT_FALSE(cloudFormatOf("x.ply.tmp"));
  EXPECT_EQ(cloudFormatName(CloudFormat::kPcd), "pcd");
}

} // namespace
