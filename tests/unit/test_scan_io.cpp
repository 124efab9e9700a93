// ici-scan/1 reading and writing (core/io/scan_io): round trips and the error messages of malformed scans.

#include <gtest/gtest.h>

#include <fstream>
#include <random>

#include <opencv2/imgcodecs.hpp>

#include "core/io/scan_io.h"

#include "tests/unit/temp_dir.h"

namespace {

using namespace ici;
namespace fs = std::filesystem;

class TempDir : public ici::test::TempDir {
public:
  TempDir() : ici::test::TempDir("ici_scan_io") {}
};

void writeText(const fs::path &p, const std::string &text) { std::ofstream(p, std::ios::binary) << text; }

ScanInfo sampleInfo(int bitDepth = 8) {
  ScanInfo info;
  info.sensor = {40, 30, bitDepth};
  info.optics.pixelPitchMm = 0.1 + 0.2; // not exactly representable: checks round-trip formatting
  info.optics.projectionCenterMm = -123.456789012345;
  info.optics.u0 = 19.5;
  info.optics.v0 = 14.25;
  info.lights = {{"C1", {0.0, -0.6, 0.8}}, {"C2", {0.6, 0.0, 0.8}}};
  return info;
}

ScanInfo plateTelecentric() {
  ScanInfo info = sampleInfo();
  info.optics.projectionCenterMm.reset();
  return info;
}

const char *kGoodYaml = R"(format: ici-scan/1
sensor: {width: 40, height: 30, bit_depth: 8}
optics: {pixel_pitch_mm: 0.022, projection_center_mm: 300.0, principal_point_px: [19.5, 14.5]}
transport: {axis: v}
lights:
  - {name: C1, direction: [0.0, -0.6, 0.8]}
  - {name: C2, direction: [0.0, 0.6, 0.8]}
)";

std::string replaced(std::string s, const std::string &from, const std::string &to) {
  const auto pos = s.find(from);
  EXPECT_NE(pos, std::string::npos) << from;
  return s.replace(pos, from.size(), to);
}

// Expects parse to throw a FormatError whose message contains every fragment.
template <typename F> void expectFormatError(F &&f, std::initializer_list<std::string> fragments) {
  try {
    f();
    ADD_FAILURE() << "no FormatError";
  } catch (const FormatError &e) {
    for (const auto &frag : fragments)
      EXPECT_NE(std::string(e.what()).find(frag), std::string::npos)
          << "message '" << e.what() << "' lacks '" << frag << "'";
  }
}

TEST(ScanYaml, ParsesTheDesignExample) {
  const ScanInfo info = parseScanYaml(kGoodYaml, "scan.yaml");
  EXPECT_EQ(info.sensor.width, 40);
  EXPECT_EQ(info.sensor.height, 30);
  EXPECT_EQ(info.sensor.bitDepth, 8);
  EXPECT_DOUBLE_EQ(info.optics.pixelPitchMm, 0.022);
  ASSERT_TRUE(info.optics.projectionCenterMm.has_value());
  EXPECT_DOUBLE_EQ(*info.optics.projectionCenterMm, 300.0);
  EXPECT_DOUBLE_EQ(info.optics.u0, 19.5);
  EXPECT_DOUBLE_EQ(info.optics.v0, 14.5);
  ASSERT_EQ(info.lights.size(), 2u);
  EXPECT_EQ(info.lights[1].name, "C2");
  EXPECT_DOUBLE_EQ(info.lights[1].direction[1], 0.6);
}

TEST(ScanYaml, NormalisesDirectionsAndAcceptsTelecentricAndExtensions) {
  std::string y = replaced(kGoodYaml, "[0.0, -0.6, 0.8]", "[0, -3, 4]");
  y = replaced(y, "projection_center_mm: 300.0", "projection_center_mm: null");
  y += "simulation: {scene: pyramid, seed: 3}\n"; // unknown top-level block: ignored
  const ScanInfo info = parseScanYaml(y, "scan.yaml");
  EXPECT_TRUE(info.optics.telecentric());
  EXPECT_NEAR(info.lights[0].direction[1], -0.6, 1e-15);
  EXPECT_NEAR(info.lights[0].direction[2], 0.8, 1e-15);

  const ScanInfo absent = parseScanYaml(replaced(kGoodYaml, "projection_center_mm: 300.0, ", ""), "s.yaml");
  EXPECT_TRUE(absent.optics.telecentric());
}

TEST(ScanYaml, MalformedNamesFileLineAndField) {
  expectFormatError([] { parseScanYaml(replaced(kGoodYaml, "ici-scan/1", "ici-scan/2"), "scan.yaml"); },
                    {"scan.yaml:1: format:", "ici-scan/2", "expected ici-scan/1"});
  expectFormatError([] { parseScanYaml(replaced(kGoodYaml, "width: 40, ", ""), "scan.yaml"); },
                    {"scan.yaml:2: sensor.width: missing"});
  expectFormatError([] { parseScanYaml(replaced(kGoodYaml, "0.022", "-0.022"), "scan.yaml"); },
                    {"scan.yaml:3: optics.pixel_pitch_mm:", "expected a number > 0"});
  expectFormatError([] { parseScanYaml(replaced(kGoodYaml, "width: 40", "width: 100000"), "scan.yaml"); },
                    {"scan.yaml:2: sensor.width:", "100000", "out of range"});
  expectFormatError([] { parseScanYaml(replaced(kGoodYaml, "bit_depth: 8", "bit_depth: 12"), "scan.yaml"); },
                    {"scan.yaml:2: sensor.bit_depth:", "expected 8 or 16"});
  expectFormatError([] { parseScanYaml(replaced(kGoodYaml, "width: 40", "widht: 40"), "scan.yaml"); },
                    {"scan.yaml:2: sensor.widht: unknown key"});
  expectFormatError([] { parseScanYaml(replaced(kGoodYaml, "axis: v", "axis: u"), "scan.yaml"); },
                    {"scan.yaml:4: transport.axis:", "expected v"});
  expectFormatError([] { parseScanYaml(replaced(kGoodYaml, "[0.0, 0.6, 0.8]", "[0.0, 0.6, -0.8]"), "scan.yaml"); },
                    {"scan.yaml:7: lights[1].direction:", "below the surface"});
  expectFormatError([] { parseScanYaml(replaced(kGoodYaml, "[0.0, 0.6, 0.8]", "[0, 0, 0]"), "scan.yaml"); },
                    {"scan.yaml:7: lights[1].direction:", "zero"});
  expectFormatError([] { parseScanYaml(replaced(kGoodYaml, "[0.0, 0.6, 0.8]", "[0, .nan, 1]"), "scan.yaml"); },
                    {"scan.yaml:7: lights[1].direction[1]:", "finite"});
  expectFormatError([] { parseScanYaml(replaced(kGoodYaml, "name: C2", "name: C1"), "scan.yaml"); },
                    {"scan.yaml:7: lights[1].name:", "duplicate"});
  expectFormatError([] { parseScanYaml(replaced(kGoodYaml, "name: C2", "name: ../x"), "scan.yaml"); },
                    {"scan.yaml:7: lights[1].name:"});
  expectFormatError([] { parseScanYaml(replaced(kGoodYaml, "sensor: {", "sensor: {{"), "scan.yaml"); },
                    {"scan.yaml:2:", "yaml"});
  expectFormatError([] { parseScanYaml(std::string(kGoodYaml) + "sensor: {width: 1}\n", "scan.yaml"); },
                    {"scan.yaml:8: sensor: duplicate key"});
  std::string nine = kGoodYaml;
  for (int i = 0; i < 7; ++i)
    nine += "  - {name: X" + std::to_string(i) + ", direction: [0, 0, 1]}\n";
  expectFormatError([&] { parseScanYaml(nine, "scan.yaml"); }, {"scan.yaml:6: lights:", "1..8"});
}

TEST(ScanYaml, FormatRoundTripsAwkwardNames) {
  ScanInfo info = sampleInfo();
  info.lights = {{"null", {0, 0, 1}}, {"True", {0, 0, 1}}, {"1e3", {0, 0, 1}}, {"C1", {0, 0, 1}}};
  const std::string text = formatScanYaml(info);
  EXPECT_NE(text.find("{name: C1,"), std::string::npos) << text; // DESIGN §2 layout where possible
  const ScanInfo back = parseScanYaml(text, "scan.yaml");
  ASSERT_EQ(back.lights.size(), info.lights.size());
  for (size_t i = 0; i < info.lights.size(); ++i)
    EXPECT_EQ(back.lights[i].name, info.lights[i].name);
  EXPECT_TRUE(parseScanYaml(formatScanYaml(plateTelecentric()), "s").optics.telecentric());
}

TEST(FramesCsv, ParsesToleratingCrAndGaps) {
  const ScanInfo info = parseScanYaml(kGoodYaml, "scan.yaml");
  const auto rows = parseFramesCsv("index,timestamp_ns,light,transport_mm \r\n0,100,0,0.5\r\n2,300,1,-1e-3\r\n\n",
                                   "frames.csv", info);
  ASSERT_EQ(rows.size(), 2u);
  EXPECT_EQ(rows[1].index, 2);
  EXPECT_EQ(rows[1].timestampNs, 300);
  EXPECT_EQ(rows[1].light, 1);
  EXPECT_DOUBLE_EQ(rows[1].transportMm, -1e-3);
}

TEST(FramesCsv, MalformedNamesLineAndField) {
  const ScanInfo info = parseScanYaml(kGoodYaml, "scan.yaml");
  const std::string h = "index,timestamp_ns,light,transport_mm\n";
  auto parse = [&](const std::string &t) { return [&, t] { (void)parseFramesCsv(t, "frames.csv", info); }; };
  expectFormatError(parse(h + "0,0,0,0\n1,1,1,0.1\n2,2,2,0.2\n"), {"frames.csv:4: light:", "out of range"});
  expectFormatError(parse(h + "0,0,0,0\n5,1,1,0.1\n5,2,0,0.2\n"), {"frames.csv:4: index:", "strictly increasing"});
  expectFormatError(parse(h + "0,9,0,0\n1,8,1,0.1\n"), {"frames.csv:3: timestamp_ns:"});
  expectFormatError(parse("index,timestamp,light,transport_mm\n0,0,0,0\n"), {"frames.csv:1: header:"});
  expectFormatError(parse(h), {"frames.csv:1: row:", "no frames"});
  expectFormatError(parse(""), {"frames.csv:1: header:"});
  expectFormatError(parse(h + "0,0,0,nan\n"), {"frames.csv:2: transport_mm:"});
  expectFormatError(parse(h + "0,0,0\n"), {"frames.csv:2: row:", "3 fields"});
  expectFormatError(parse(h + "0,0,0,1,2\n"), {"frames.csv:2: row:"});
  expectFormatError(parse(h + "x,0,0,1\n"), {"frames.csv:2: index:"});
  expectFormatError(parse(h + "-1,0,0,1\n"), {"frames.csv:2: index:"});
}

TEST(ScanFiles, RoundTrip8And16Bit) {
  for (int depth : {8, 16}) {
    TempDir tmp;
    const ScanInfo info = sampleInfo(depth);
    std::mt19937 rng(depth);
    std::vector<cv::Mat> images;
    std::vector<FrameRecord> recs;
    {
      ScanWriter w(tmp.path(), info, "simulation:\n  scene: plate\n");
      for (int i = 0; i < 4; ++i) {
        cv::Mat img(info.sensor.height, info.sensor.width, depth == 8 ? CV_8UC1 : CV_16UC1);
        cv::randu(img, 0, depth == 8 ? 256 : 65536);
        const FrameRecord r{i == 3 ? 1'000'001 : i * 2, 1000 * i, i % 2, 0.1 * i + 1e-9};
        w.writeFrame(r, img);
        images.push_back(img);
        recs.push_back(r);
      }
      // close() by the destructor
    }
    const ScanReader reader(tmp.path());
    EXPECT_EQ(reader.info().sensor.bitDepth, depth);
    EXPECT_EQ(reader.info().optics.pixelPitchMm, info.optics.pixelPitchMm); // exact: shortest round trip
    EXPECT_EQ(*reader.info().optics.projectionCenterMm, *info.optics.projectionCenterMm);
    EXPECT_EQ(reader.info().optics.v0, 14.25);
    ASSERT_EQ(reader.frames().size(), recs.size());
    for (size_t i = 0; i < recs.size(); ++i) {
      EXPECT_EQ(reader.frames()[i].index, recs[i].index);
      EXPECT_EQ(reader.frames()[i].timestampNs, recs[i].timestampNs);
      EXPECT_EQ(reader.frames()[i].light, recs[i].light);
      EXPECT_EQ(reader.frames()[i].transportMm, recs[i].transportMm);
      const cv::Mat back = reader.readFrame(reader.frames()[i]);
      EXPECT_EQ(back.type(), images[i].type());
      EXPECT_EQ(cv::norm(back, images[i], cv::NORM_INF), 0.0);
    }
    EXPECT_EQ(reader.framePath(2).filename(), "000002.png");
    EXPECT_EQ(reader.framePath(1'000'001).filename(), "1000001.png");
    // No temporary files left behind.
    for (const auto &e : fs::recursive_directory_iterator(tmp.path()))
      EXPECT_EQ(e.path().filename().string().find(".tmp."), std::string::npos) << e.path();
  }
}

// setPngCompression(0) stores the frames' PNGs without compression (the benchmark's frames, cheapest to
// decode): the same pixels, read back by the ordinary reader, in files larger than level 9's.
TEST(ScanFiles, UncompressedFramesReadBackTheSame) {
  TempDir tmp;
  const ScanInfo info = sampleInfo(8);
  cv::Mat img(info.sensor.height, info.sensor.width, CV_8UC1);
  for (int v = 0; v < img.rows; ++v)
    for (int u = 0; u < img.cols; ++u) img.at<uint8_t>(v, u) = static_cast<uint8_t>((u / 4 + v / 3) % 7 * 30);
  uintmax_t bytes[2] = {0, 0};
  for (int k = 0; k < 2; ++k) {
    const auto dir = tmp.path() / (k == 0 ? "stored" : "deflated");
    {
      ScanWriter w(dir, info);
      w.setPngCompression(k == 0 ? 0 : 9);
      w.writeFrame({0, 0, 0, 0.0}, img);
    }
    const ScanReader reader(dir);
    EXPECT_EQ(cv::norm(reader.readFrame(reader.frames()[0]), img, cv::NORM_INF), 0.0);
    bytes[k] = fs::file_size(reader.framePath(0));
  }
  EXPECT_GT(bytes[0], static_cast<uintmax_t>(img.total())) << "level 0 stores every byte";
  EXPECT_LT(bytes[1], bytes[0] / 4) << "level 9 compresses this repetitive frame";
}

TEST(ScanFiles, WriterRefusesWhatReadersWouldReject) {
  TempDir tmp;
  ScanInfo bad = sampleInfo();
  bad.optics.pixelPitchMm = -1.0;
  EXPECT_THROW(ScanWriter(tmp.path() / "a", bad), std::invalid_argument);
  ScanWriter w(tmp.path() / "b", sampleInfo());
  EXPECT_THROW(w.writeFrame({0, 0, 2, 0.0}, cv::Mat(30, 40, CV_8UC1, cv::Scalar(0))), std::invalid_argument);
  EXPECT_THROW(w.writeFrame({0, 0, 0, 0.0}, cv::Mat(31, 40, CV_8UC1, cv::Scalar(0))), std::invalid_argument);
  w.writeFrame({3, 0, 0, 0.0}, cv::Mat(30, 40, CV_8UC1, cv::Scalar(0)));
  EXPECT_THROW(w.writeFrame({3, 1, 1, 0.0}, cv::Mat(30, 40, CV_8UC1, cv::Scalar(0))), std::invalid_argument);
}

TEST(ScanFiles, ReadFrameChecksPngBeforeDecoding) {
  TempDir tmp;
  {
    ScanWriter w(tmp.path(), sampleInfo());
    for (int i = 0; i < 4; ++i)
      w.writeFrame({i, i, 0, 0.0}, cv::Mat(30, 40, CV_8UC1, cv::Scalar(i)));
  }
  // Frame 1: wrong size. Frame 2: colour. Frame 3: a header claiming 100000 x 100000 (and no data).
  cv::imwrite((tmp.path() / "frames/000001.png").string(), cv::Mat(31, 40, CV_8UC1, cv::Scalar(0)));
  cv::imwrite((tmp.path() / "frames/000002.png").string(), cv::Mat(30, 40, CV_8UC3, cv::Scalar(0)));
  {
    std::string hdr = "\x89PNG\r\n\x1a\n";
    hdr += std::string("\0\0\0\x0dIHDR", 8);
    hdr += std::string("\x00\x01\x86\xa0\x00\x01\x86\xa0\x08\x00\x00\x00\x00", 13);
    hdr += std::string(4, '\0');
    writeText(tmp.path() / "frames/000003.png", hdr);
  }
  const ScanReader r(tmp.path());
  EXPECT_NO_THROW((void)r.readFrame(r.frames()[0]));
  expectFormatError([&] { (void)r.readFrame(r.frames()[1]); }, {"000001.png: png.size: 40x31", "expected 40x30"});
  expectFormatError([&] { (void)r.readFrame(r.frames()[2]); }, {"000002.png: png.color_type:"});
  expectFormatError([&] { (void)r.readFrame(r.frames()[3]); }, {"000003.png: png.size: 100000x100000"});
  fs::remove(tmp.path() / "frames/000000.png");
  expectFormatError([&] { (void)r.readFrame(r.frames()[0]); }, {"000000.png: file: missing"});
  // 16-bit scan.yaml against 8-bit PNGs: depth mismatch.
  writeText(tmp.path() / "scan.yaml", formatScanYaml(sampleInfo(16)));
  const ScanReader r16(tmp.path());
  cv::imwrite((tmp.path() / "frames/000000.png").string(), cv::Mat(30, 40, CV_8UC1, cv::Scalar(0)));
  expectFormatError([&] { (void)r16.readFrame(r16.frames()[0]); }, {"png.bit_depth: 8", "expected 16"});
}

TEST(ScanFiles, PngHeaderFromMemory) {
  // Signature, IHDR of 100000 x 100000, 16 bit, grayscale: read as given (readFrame compares it to scan.yaml).
  std::vector<unsigned char> b = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n', 0, 0, 0, 13, 'I', 'H', 'D', 'R',
                                  0, 1, 0x86, 0xa0, 0, 1, 0x86, 0xa0, 16, 0, 0, 0, 0, 0, 0, 0, 0};
  const PngHeader h = parsePngHeader(b.data(), b.size(), "f.png");
  EXPECT_EQ(h.width, 100000u);
  EXPECT_EQ(h.height, 100000u);
  EXPECT_EQ(h.bitDepth, 16u);
  EXPECT_EQ(h.colorType, 0u);
  expectFormatError([&] { (void)parsePngHeader(b.data(), b.size() - 1, "f.png"); }, {"f.png: png: truncated header"});
  b[12] = 'X';
  expectFormatError([&] { (void)parsePngHeader(b.data(), b.size(), "f.png"); }, {"f.png: png.IHDR: missing"});
  b[1] = 'Q';
  expectFormatError([&] { (void)parsePngHeader(b.data(), b.size(), "f.png"); }, {"f.png: png: bad signature"});
}

TEST(ScanFiles, ReaderNamesMissingAndBadFiles) {
  TempDir tmp;
  expectFormatError([&] { ScanReader r(tmp.path()); }, {"scan.yaml: file: missing"});
  writeText(tmp.path() / "scan.yaml", kGoodYaml);
  expectFormatError([&] { ScanReader r(tmp.path()); }, {"frames.csv: file: missing"});
  writeText(tmp.path() / "frames.csv", "index,timestamp_ns,light,transport_mm\n0,0,0,0\n1,1,7,0\n");
  expectFormatError([&] { ScanReader r(tmp.path()); }, {"frames.csv:3: light: 7 out of range"});
}

} // namespace
