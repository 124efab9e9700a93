#include "core/io/scan_io.h"

#include <fcntl.h>
#include <unistd.h>

#include <array>
#include <atomic>
#include <cctype>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <sstream>

#include <opencv2/imgcodecs.hpp>
#include <spdlog/spdlog.h>

#include "core/io/io_util.h"

namespace ici {

using io_detail::formatDouble;
using io_detail::parseWhole;
using io_detail::YamlFields;

namespace {

constexpr std::string_view kFormat = "ici-scan/1";
constexpr std::string_view kFramesHeader = "index,timestamp_ns,light,transport_mm";

std::string rtrim(std::string_view s) {
  size_t n = s.size();
  while (n > 0 && (s[n - 1] == ' ' || s[n - 1] == '\t' || s[n - 1] == '\r'))
    --n;
  return std::string(s.substr(0, n));
}

std::string trim(std::string_view s) {
  std::string r = rtrim(s);
  size_t i = 0;
  while (i < r.size() && (r[i] == ' ' || r[i] == '\t'))
    ++i;
  return r.substr(i);
}

std::string readWholeFile(const std::filesystem::path &path, uintmax_t maxBytes) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec))
    throw FormatError(path.string() + ": file: missing or not a regular file (expected a readable file)");
  const uintmax_t size = std::filesystem::file_size(path, ec);
  if (ec)
    throw FormatError(path.string() + ": file: cannot stat: " + ec.message());
  if (size > maxBytes)
    throw FormatError(path.string() + ": file: " + std::to_string(size) + " bytes is too large (expected at most " +
                      std::to_string(maxBytes) + ")");
  std::ifstream in(path, std::ios::binary);
  if (!in)
    throw FormatError(path.string() + ": file: cannot open: " + std::strerror(errno));
  std::string text(static_cast<size_t>(size), '\0');
  in.read(text.data(), static_cast<std::streamsize>(size));
  text.resize(static_cast<size_t>(in.gcount()));
  return text;
}

// Light names plain as in DESIGN §2 where YAML reads them back as the same string, else quoted.
std::string yamlName(const std::string &name) {
  std::string lower;
  for (char c : name)
    lower += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  static const char *kReserved[] = {"null", "true", "false", "yes", "no", "on", "off", "y", "n"};
  bool plain = !name.empty() && std::isalpha(static_cast<unsigned char>(name[0]));
  for (char c : name)
    plain = plain && (std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-' || c == '.');
  for (const char *r : kReserved)
    plain = plain && lower != r;
  return plain ? name : io_detail::yamlQuote(name);
}

constexpr size_t kPngHeaderBytes = 33; // signature (8) + IHDR length/type (8) + IHDR data (13) + CRC (4)

uint32_t readBe32(const unsigned char *p) {
  return (uint32_t{p[0]} << 24) | (uint32_t{p[1]} << 16) | (uint32_t{p[2]} << 8) | uint32_t{p[3]};
}

} // namespace

// ---------------------------------------------------------------------------------------------
// scan.yaml

ScanInfo parseScanYaml(const std::string &text, const std::string &fileName) {
  const YAML::Node root = io_detail::loadYaml(text, fileName);
  const YamlFields f(fileName);
  if (!root.IsMap())
    f.fail(root, "scan.yaml", "document is not a mapping (expected format/sensor/optics/...)");
  // Unknown top-level keys are ignored on purpose: they are extension blocks (the simulator's
  // `simulation:`, a recorder's `camera:`) that a reader of ici-scan/1 need not understand. Inside the
  // sections defined by ici-scan/1 every key must be known, so a typo never passes silently.

  f.checkNoDuplicates(root);
  const YAML::Node format = f.require(root, "format", "format");
  if (f.getString(format, "format") != kFormat)
    f.fail(format, "format", "'" + format.Scalar() + "' (expected " + std::string(kFormat) + ")");

  ScanInfo info;

  const YAML::Node sensor = f.require(root, "sensor", "sensor");
  f.requireMap(sensor, "sensor");
  f.checkKeys(sensor, "sensor", {"width", "height", "bit_depth"});
  info.sensor.width =
      static_cast<int>(f.getIntIn(f.require(sensor, "width", "sensor.width"), "sensor.width", 1, kMaxSensorSide));
  info.sensor.height =
      static_cast<int>(f.getIntIn(f.require(sensor, "height", "sensor.height"), "sensor.height", 1, kMaxSensorSide));
  {
    const YAML::Node bd = f.require(sensor, "bit_depth", "sensor.bit_depth");
    const long long v = f.getInt(bd, "sensor.bit_depth");
    if (v != 8 && v != 16)
      f.fail(bd, "sensor.bit_depth", std::to_string(v) + " (expected 8 or 16)");
    info.sensor.bitDepth = static_cast<int>(v);
  }

  const YAML::Node optics = f.require(root, "optics", "optics");
  f.requireMap(optics, "optics");
  f.checkKeys(optics, "optics", {"pixel_pitch_mm", "projection_center_mm", "principal_point_px"});
  {
    const YAML::Node pp = f.require(optics, "pixel_pitch_mm", "optics.pixel_pitch_mm");
    const double pitch = f.getDouble(pp, "optics.pixel_pitch_mm");
    if (!(pitch > 0.0))
      f.fail(pp, "optics.pixel_pitch_mm", formatDouble(pitch) + " (expected a number > 0)");
    info.optics.pixelPitchMm = pitch;
  }
  if (const YAML::Node zc = optics["projection_center_mm"]; zc.IsDefined() && !zc.IsNull()) {
    const double z = f.getDouble(zc, "optics.projection_center_mm");
    if (z == 0.0)
      f.fail(zc, "optics.projection_center_mm",
             "0 (expected a non-zero signed distance in mm, or null for telecentric optics)");
    info.optics.projectionCenterMm = z;
  }
  if (const YAML::Node pp = optics["principal_point_px"]; pp.IsDefined()) {
    const auto uv = f.getDoubles(pp, "optics.principal_point_px", 2);
    info.optics.u0 = uv[0];
    info.optics.v0 = uv[1];
  } else {
    // Absent: the optical axis through the sensor centre.
    info.optics.u0 = (info.sensor.width - 1) / 2.0;
    info.optics.v0 = (info.sensor.height - 1) / 2.0;
  }

  const YAML::Node transport = f.require(root, "transport", "transport");
  f.requireMap(transport, "transport");
  f.checkKeys(transport, "transport", {"axis"});
  {
    const YAML::Node axis = f.require(transport, "axis", "transport.axis");
    if (f.getString(axis, "transport.axis") != "v")
      f.fail(axis, "transport.axis", "'" + axis.Scalar() + "' (expected v: transport along the image rows)");
  }

  const YAML::Node lights = f.require(root, "lights", "lights");
  if (!lights.IsSequence() || lights.size() < 1 || lights.size() > static_cast<size_t>(kMaxLights))
    f.fail(lights, "lights",
           "not a list of 1.." + std::to_string(kMaxLights) + " lights (expected 1.." + std::to_string(kMaxLights) +
               " entries {name, direction})");
  for (size_t i = 0; i < lights.size(); ++i) {
    const YAML::Node l = lights[i];
    const std::string field = "lights[" + std::to_string(i) + "]";
    f.requireMap(l, field);
    f.checkKeys(l, field, {"name", "direction"});
    Light light;
    const YAML::Node name = f.require(l, "name", field + ".name");
    light.name = f.getString(name, field + ".name");
    if (!io_detail::validLightName(light.name))
      f.fail(name, field + ".name",
             "'" + light.name + "' (expected 1..64 characters of A-Z a-z 0-9 _ - ., not starting with '.')");
    for (const auto &other : info.lights)
      if (other.name == light.name)
        f.fail(name, field + ".name", "'" + light.name + "' duplicate light name");
    const YAML::Node dir = f.require(l, "direction", field + ".direction");
    const auto d = f.getDoubles(dir, field + ".direction", 3);
    const double norm = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    if (!(norm > 1e-12) || !std::isfinite(norm))
      f.fail(dir, field + ".direction", "zero or non-finite vector (expected a direction toward the light)");
    for (int k = 0; k < 3; ++k)
      light.direction[k] = d[k] / norm;
    if (!(light.direction[2] > 0.0))
      f.fail(dir, field + ".direction", "z <= 0 points below the surface (expected a light above it, z > 0)");
    info.lights.push_back(light);
  }
  return info;
}

std::string formatScanYaml(const ScanInfo &info) {
  std::ostringstream o;
  const Optics &op = info.optics;
  o << "format: " << kFormat << "\n";
  o << "sensor: {width: " << info.sensor.width << ", height: " << info.sensor.height
    << ", bit_depth: " << info.sensor.bitDepth << "}\n";
  o << "optics: {pixel_pitch_mm: " << io_detail::formatYamlDouble(op.pixelPitchMm) << ", projection_center_mm: "
    << (op.projectionCenterMm ? io_detail::formatYamlDouble(*op.projectionCenterMm) : std::string("null"))
    << ", principal_point_px: [" << io_detail::formatYamlDouble(op.u0) << ", " << io_detail::formatYamlDouble(op.v0)
    << "]}\n";
  o << "transport: {axis: v}\n";
  o << "lights:\n";
  for (const auto &l : info.lights) {
    o << "  - {name: " << yamlName(l.name) << ", direction: [" << io_detail::formatYamlDouble(l.direction[0]) << ", "
      << io_detail::formatYamlDouble(l.direction[1]) << ", " << io_detail::formatYamlDouble(l.direction[2]) << "]}\n";
  }
  return o.str();
}

// ---------------------------------------------------------------------------------------------
// frames.csv

std::vector<FrameRecord> parseFramesCsv(const std::string &text, const std::string &fileName, const ScanInfo &info) {
  std::vector<FrameRecord> rows;
  size_t pos = 0;
  int line = 0;
  bool sawHeader = false;
  auto fail = [&](const std::string &field, const std::string &problem) {
    throw FormatError(fileName + ":" + std::to_string(line) + ": " + field + ": " + problem);
  };
  while (pos < text.size()) {
    size_t end = text.find('\n', pos);
    if (end == std::string::npos)
      end = text.size();
    const std::string raw = rtrim(std::string_view(text).substr(pos, end - pos));
    pos = end + 1;
    ++line;
    if (!sawHeader) {
      if (raw != kFramesHeader)
        fail("header", "'" + raw + "' (expected " + std::string(kFramesHeader) + ")");
      sawHeader = true;
      continue;
    }
    if (trim(raw).empty())
      continue; // blank lines (e.g. a trailing newline) carry nothing
    if (rows.size() >= kMaxFrames)
      fail("index", "more than " + std::to_string(kMaxFrames) + " frames");

    std::array<std::string, 4> cols;
    size_t c = 0, start = 0;
    for (size_t i = 0; i <= raw.size(); ++i) {
      if (i == raw.size() || raw[i] == ',') {
        if (c >= cols.size())
          fail("row", "more than 4 fields (expected index,timestamp_ns,light,transport_mm)");
        cols[c++] = trim(std::string_view(raw).substr(start, i - start));
        start = i + 1;
      }
    }
    if (c != cols.size())
      fail("row", std::to_string(c) + " fields (expected 4: index,timestamp_ns,light,transport_mm)");

    FrameRecord r;
    if (!parseWhole(cols[0], r.index) || r.index < 0)
      fail("index", "'" + cols[0] + "' (expected a non-negative integer)");
    if (!parseWhole(cols[1], r.timestampNs))
      fail("timestamp_ns", "'" + cols[1] + "' (expected an integer)");
    long long light = 0;
    if (!parseWhole(cols[2], light))
      fail("light", "'" + cols[2] + "' (expected an integer)");
    if (light < 0 || light >= static_cast<long long>(info.lights.size()))
      fail("light", std::to_string(light) + " out of range (expected 0.." + std::to_string(info.lights.size() - 1) +
                        ", the index into scan.yaml lights)");
    r.light = static_cast<int>(light);
    std::string t = cols[3];
    if (!t.empty() && t.front() == '+')
      t.erase(0, 1);
    if (!parseWhole(t, r.transportMm) || !std::isfinite(r.transportMm))
      fail("transport_mm", "'" + cols[3] + "' (expected a finite number)");
    if (!rows.empty()) {
      if (r.index <= rows.back().index)
        fail("index", std::to_string(r.index) + " after " + std::to_string(rows.back().index) +
                          " (expected strictly increasing frame indices)");
      if (r.timestampNs < rows.back().timestampNs)
        fail("timestamp_ns", std::to_string(r.timestampNs) + " after " + std::to_string(rows.back().timestampNs) +
                                 " (expected non-decreasing time stamps)");
    }
    rows.push_back(r);
  }
  if (!sawHeader) {
    line = 1;
    fail("header", "empty file (expected " + std::string(kFramesHeader) + ")");
  }
  if (rows.empty())
    fail("row", "no frames (expected at least one row after the header)");
  return rows;
}

// ---------------------------------------------------------------------------------------------
// ScanReader

ScanReader::ScanReader(const std::filesystem::path &dir) : dir_(dir) {
  const auto yamlPath = dir / "scan.yaml";
  info_ = parseScanYaml(readWholeFile(yamlPath, kMaxScanYamlBytes), yamlPath.string());
  const auto csvPath = dir / "frames.csv";
  frames_ = parseFramesCsv(readWholeFile(csvPath, kMaxFramesCsvBytes), csvPath.string(), info_);
}

std::filesystem::path framePathIn(const std::filesystem::path &dir, int64_t index) {
  std::string digits = std::to_string(index);
  if (digits.size() < 6)
    digits.insert(0, 6 - digits.size(), '0');
  return dir / "frames" / (digits + ".png");
}

std::filesystem::path ScanReader::framePath(int64_t index) const { return framePathIn(dir_, index); }

PngHeader readPngHeader(const std::filesystem::path &path) {
  const std::string file = path.string();
  std::ifstream in(path, std::ios::binary);
  if (!in)
    throw FormatError(file + ": file: missing or unreadable (expected the frame's PNG)");
  std::array<unsigned char, kPngHeaderBytes> b{};
  in.read(reinterpret_cast<char *>(b.data()), b.size());
  return parsePngHeader(b.data(), static_cast<size_t>(in.gcount()), file);
}

PngHeader parsePngHeader(const unsigned char *b, size_t size, const std::string &file) {
  if (size < kPngHeaderBytes)
    throw FormatError(file + ": png: truncated header (expected a PNG file)");
  static constexpr std::array<unsigned char, 8> kSig{0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  if (!std::equal(kSig.begin(), kSig.end(), b))
    throw FormatError(file + ": png: bad signature (expected a PNG file)");
  if (readBe32(&b[8]) != 13 || std::memcmp(&b[12], "IHDR", 4) != 0)
    throw FormatError(file + ": png.IHDR: missing (expected IHDR as the first chunk)");
  PngHeader h;
  h.width = readBe32(&b[16]);
  h.height = readBe32(&b[20]);
  h.bitDepth = b[24];
  h.colorType = b[25];
  return h;
}

cv::Mat ScanReader::readFrame(const FrameRecord &rec) const {
  const auto path = framePath(rec.index);
  const std::string file = path.string();
  const Sensor &s = info_.sensor;
  // Check the header before decoding, so a hostile or wrong file cannot make the decoder allocate.
  const PngHeader h = readPngHeader(path);
  if (h.colorType != 0)
    throw FormatError(file + ": png.color_type: " + std::to_string(h.colorType) + " (expected 0, grayscale)");
  if (h.bitDepth != static_cast<uint32_t>(s.bitDepth))
    throw FormatError(file + ": png.bit_depth: " + std::to_string(h.bitDepth) + " (expected " +
                      std::to_string(s.bitDepth) + " = sensor.bit_depth)");
  if (h.width != static_cast<uint32_t>(s.width) || h.height != static_cast<uint32_t>(s.height))
    throw FormatError(file + ": png.size: " + std::to_string(h.width) + "x" + std::to_string(h.height) + " (expected " +
                      std::to_string(s.width) + "x" + std::to_string(s.height) + " = sensor.width x sensor.height)");
  cv::Mat img = cv::imread(file, cv::IMREAD_UNCHANGED);
  if (img.empty())
    throw FormatError(file + ": png: cannot decode (expected a valid PNG)");
  const int want = s.bitDepth == 8 ? CV_8UC1 : CV_16UC1;
  if (img.type() != want || img.cols != s.width || img.rows != s.height)
    throw FormatError(file + ": png: decoded as " + std::to_string(img.cols) + "x" + std::to_string(img.rows) +
                      " type " + std::to_string(img.type()) + " (expected the sensor's size and depth)");
  return img;
}

// ---------------------------------------------------------------------------------------------
// ScanWriter

ScanWriter::ScanWriter(const std::filesystem::path &dir, const ScanInfo &info, const std::string &extraYaml)
    : dir_(dir), info_(info) {
  std::string text = formatScanYaml(info);
  if (!extraYaml.empty()) {
    text += extraYaml;
    if (text.back() != '\n')
      text += '\n';
  }
  // Refuse to write what no reader would accept: parse our own output.
  try {
    info_ = parseScanYaml(text, "scan.yaml (being written)");
  } catch (const FormatError &e) {
    throw std::invalid_argument(std::string("ScanWriter: invalid scan: ") + e.what());
  }
  // Keep the caller's directions as given (parse normalises; a writer should not change data).
  info_.lights = info.lights;
  std::filesystem::create_directories(dir_ / "frames");
  writeFileAtomic(dir_ / "scan.yaml", text);
}

ScanWriter::~ScanWriter() {
  if (closed_)
    return;
  try {
    close();
  } catch (const std::exception &e) {
    spdlog::error("ScanWriter: could not write {}: {}", (dir_ / "frames.csv").string(), e.what());
  }
}

void ScanWriter::writeFrame(const FrameRecord &rec, const cv::Mat &image) {
  if (closed_)
    throw std::logic_error("ScanWriter::writeFrame after close()");
  const int want = info_.sensor.bitDepth == 8 ? CV_8UC1 : CV_16UC1;
  if (image.type() != want || image.cols != info_.sensor.width || image.rows != info_.sensor.height)
    throw std::invalid_argument("ScanWriter::writeFrame: image " + std::to_string(image.cols) + "x" +
                                std::to_string(image.rows) + " type " + std::to_string(image.type()) +
                                " does not match the sensor");
  if (rec.light < 0 || rec.light >= static_cast<int>(info_.lights.size()))
    throw std::invalid_argument("ScanWriter::writeFrame: light " + std::to_string(rec.light) + " out of range");
  if (rec.index < 0 || (!rows_.empty() && rec.index <= rows_.back().index))
    throw std::invalid_argument("ScanWriter::writeFrame: frame index " + std::to_string(rec.index) +
                                " not strictly increasing");
  if (!rows_.empty() && rec.timestampNs < rows_.back().timestampNs)
    throw std::invalid_argument("ScanWriter::writeFrame: time stamp goes backwards");
  if (!std::isfinite(rec.transportMm))
    throw std::invalid_argument("ScanWriter::writeFrame: transport not finite");
  writeImageAtomic(framePathIn(dir_, rec.index), image, Durability::kNoSync, pngLevel_);
  rows_.push_back(rec);
}

void ScanWriter::close() {
  if (closed_)
    return;
  closed_ = true;
  std::string csv;
  csv.reserve(32 * (rows_.size() + 1));
  csv += kFramesHeader;
  csv += '\n';
  for (const auto &r : rows_) {
    csv += std::to_string(r.index) + ',' + std::to_string(r.timestampNs) + ',' + std::to_string(r.light) + ',' +
           formatDouble(r.transportMm) + '\n';
  }
  writeFileAtomic(dir_ / "frames.csv", csv);
}

// ---------------------------------------------------------------------------------------------
// Atomic files and images

void writeFileAtomic(const std::filesystem::path &path, std::string_view bytes, Durability durability) {
  static std::atomic<unsigned> counter{0};
  // Unique per process and call, in the same directory so rename() stays atomic (same filesystem).
  const auto tmp = path.parent_path() / ("." + path.filename().string() + ".tmp." + std::to_string(::getpid()) + "." +
                                         std::to_string(counter.fetch_add(1)));
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0)
    throw std::runtime_error("cannot create " + tmp.string() + ": " + std::strerror(errno));
  const char *p = bytes.data();
  size_t left = bytes.size();
  while (left > 0) {
    const ssize_t n = ::write(fd, p, left);
    if (n < 0 && errno == EINTR)
      continue;
    if (n <= 0) {
      const int err = errno;
      ::close(fd);
      ::unlink(tmp.c_str());
      throw std::runtime_error("cannot write " + tmp.string() + ": " + std::strerror(err));
    }
    p += n;
    left -= static_cast<size_t>(n);
  }
  if (durability == Durability::kSync && ::fsync(fd) != 0) {
    const int err = errno;
    ::close(fd);
    ::unlink(tmp.c_str());
    throw std::runtime_error("cannot fsync " + tmp.string() + ": " + std::strerror(err));
  }
  if (::close(fd) != 0) {
    const int err = errno;
    ::unlink(tmp.c_str());
    throw std::runtime_error("cannot close " + tmp.string() + ": " + std::strerror(err));
  }
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    const int err = errno;
    ::unlink(tmp.c_str());
    throw std::runtime_error("cannot rename " + tmp.string() + " to " + path.string() + ": " + std::strerror(err));
  }
}

void writeFileAtomic(const std::filesystem::path &path, std::string_view bytes) {
  writeFileAtomic(path, bytes, Durability::kSync);
}

std::string_view encodeImage(const std::filesystem::path &path, const cv::Mat &image, int pngLevel) {
  const std::string ext = path.extension().string();
  const bool tiff = ext == ".tiff" || ext == ".tif";
  if (!tiff && ext != ".png") throw std::invalid_argument("encodeImage: unsupported extension " + ext);
  if (image.empty()) throw std::invalid_argument("encodeImage: empty image for " + path.string());
  if (tiff && image.depth() != CV_32F)
    throw std::invalid_argument("encodeImage: TIFF rasters are float32, got depth " + std::to_string(image.depth()) +
                                " for " + path.string());
  cv::Mat toWrite = image;
  if (tiff && image.channels() == 3) {
    // OpenCV treats 3-channel images as BGR and stores them as RGB; reverse first so the file holds the
    // channels in our order (e.g. nx, ny, nz for normals) for any other TIFF reader.
    cv::Mat dst(image.size(), image.type());
    const int fromTo[] = {0, 2, 1, 1, 2, 0};
    cv::mixChannels(&image, 1, &dst, 1, fromTo, 3);
    toWrite = dst;
  }
  // OpenCV 4.6's default TIFF compression corrupts 3-channel float32 rasters (found by
  // test_result_io); uncompressed is what it writes for 1-channel float32 anyway.
  std::vector<int> params;
  if (tiff)
    params = {cv::IMWRITE_TIFF_COMPRESSION, 1 /* COMPRESSION_NONE */};
  else if (pngLevel >= 0)
    params = {cv::IMWRITE_PNG_COMPRESSION, std::min(pngLevel, 9)};
  // The encoded bytes go to a buffer kept per thread: the output stage writes a dozen rasters a tile, and
  // a fresh buffer each time is fresh pages each time.
  thread_local std::vector<uchar> buf;
  buf.clear();
  bool ok = false;
  try {
    ok = cv::imencode(ext, toWrite, buf, params);
  } catch (const cv::Exception &e) {
    throw std::runtime_error("cannot encode " + path.string() + ": " + e.what());
  }
  if (!ok)
    throw std::runtime_error("cannot encode " + path.string());
  return {reinterpret_cast<const char *>(buf.data()), buf.size()};
}

void writeImageAtomic(const std::filesystem::path &path, const cv::Mat &image, Durability durability, int pngLevel) {
  writeFileAtomic(path, encodeImage(path, image, pngLevel), durability);
}

void writeImageAtomic(const std::filesystem::path &path, const cv::Mat &image) {
  writeImageAtomic(path, image, Durability::kSync);
}

cv::Mat readImage(const std::filesystem::path &path, int flags) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec))
    throw FormatError(path.string() + ": file: missing (expected an image file)");
  cv::Mat img;
  try {
    img = cv::imread(path.string(), flags);
  } catch (const cv::Exception &e) {
    throw FormatError(path.string() + ": image: cannot decode: " + e.what());
  }
  if (img.empty())
    throw FormatError(path.string() + ": image: cannot decode (expected a TIFF or PNG)");
  const std::string ext = path.extension().string();
  if ((ext == ".tiff" || ext == ".tif") && img.channels() == 3) {
    // Undo the BGR/RGB swap of imread, mirror of writeImageAtomic.
    cv::Mat dst(img.size(), img.type());
    const int fromTo[] = {0, 2, 1, 1, 2, 0};
    cv::mixChannels(&img, 1, &dst, 1, fromTo, 3);
    img = dst;
  }
  return img;
}

} // namespace ici
