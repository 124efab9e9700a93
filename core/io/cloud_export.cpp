#include "core/io/cloud_export.h"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <bit>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <ostream>
#include <stdexcept>
#include <vector>

#include "core/io/io_util.h"

namespace ici {

// PLY binary_little_endian and PCD binary are written with the host's byte order.
static_assert(std::endian::native == std::endian::little,
              "cloud_export writes little-endian bodies as they lie in memory");

namespace {

using io_detail::formatDouble;

struct Fields {
  bool intensity = false;
  bool normals = false;
};

void checkPlane(const cv::Mat &m, int type, const Grid &g, const char *what) {
  if (m.type() != type || m.cols != g.width || m.rows != g.height)
    throw std::invalid_argument(std::string("point cloud: the result's ") + what + " is " + std::to_string(m.cols) +
                                "x" + std::to_string(m.rows) + " type " + std::to_string(m.type()) + " (expected " +
                                std::to_string(g.width) + "x" + std::to_string(g.height) + " type " +
                                std::to_string(type) + ", its grid)");
}

Fields checkResult(const Result &r, const CloudOptions &o) {
  if (r.status != "ok")
    throw std::invalid_argument("the result's status is " + r.status +
                                (r.failure.empty() ? std::string() : " (" + r.failure + ")") +
                                ": a result that is not ok has no point cloud");
  if (!(o.minConfidence >= 0.0 && o.minConfidence <= 1.0))
    throw std::invalid_argument("minimum confidence " + formatDouble(o.minConfidence) + " (expected 0..1)");
  if (!(r.grid.pitchMm > 0.0) || !std::isfinite(r.grid.pitchMm))
    throw std::invalid_argument("point cloud: the result's grid pitch is " + formatDouble(r.grid.pitchMm) +
                                " (expected > 0)");
  if (r.height.empty() || r.confidence.empty())
    throw std::invalid_argument(std::string("point cloud: the result has no ") +
                                (r.height.empty() ? "height" : "confidence") + " raster (a partial result?)");
  checkPlane(r.height, CV_32FC1, r.grid, "height");
  checkPlane(r.confidence, CV_32FC1, r.grid, "confidence");
  Fields f;
  if (!r.texture.empty()) {
    checkPlane(r.texture, CV_8UC1, r.grid, "texture");
    f.intensity = true;
  }
  if (!r.normals.empty()) {
    checkPlane(r.normals, CV_32FC3, r.grid, "normals");
    f.normals = true;
  }
  return f;
}

// The one rule of which cells are exported (the header's contract).
inline bool exported(float h, float c, float minConf) { return std::isfinite(h) && c > 0.0f && c >= minConf; }

size_t countIn(const Result &r, float minConf) {
  size_t n = 0;
  for (int i = 0; i < r.grid.height; ++i) {
    const float *h = r.height.ptr<float>(i);
    const float *c = r.confidence.ptr<float>(i);
    for (int j = 0; j < r.grid.width; ++j) n += exported(h[j], c[j], minConf) ? 1 : 0;
  }
  return n;
}

// Appends the bytes of `v` as they lie in memory (little-endian, asserted above).
template <typename T> void put(std::vector<char> &buf, T v) {
  char b[sizeof(T)];
  std::memcpy(b, &v, sizeof(T));
  buf.insert(buf.end(), b, b + sizeof(T));
}

void flushRow(std::ostream &out, std::vector<char> &buf) {
  out.write(buf.data(), static_cast<std::streamsize>(buf.size()));
  if (!out) throw std::runtime_error("point cloud: writing the stream failed");
  buf.clear();
}

std::string gridComment(const Grid &g) {
  return "grid origin_mm " + formatDouble(g.x0Mm) + " " + formatDouble(g.y0Mm) + " pitch_mm " +
         formatDouble(g.pitchMm) + " size " + std::to_string(g.width) + " " + std::to_string(g.height);
}

// One binary point: x, y, z, confidence, then intensity as Intensity (PLY: uchar, PCD: float) and the
// normal, when the result has them.
template <typename Intensity>
void putPoint(std::vector<char> &buf, const Result &r, const Fields &f, int i, int j, float y) {
  put(buf, static_cast<float>(r.grid.xOf(j)));
  put(buf, y);
  put(buf, r.height.ptr<float>(i)[j]);
  put(buf, r.confidence.ptr<float>(i)[j]);
  if (f.intensity) put(buf, static_cast<Intensity>(r.texture.ptr<uint8_t>(i)[j]));
  if (f.normals) {
    const cv::Vec3f nv = r.normals.at<cv::Vec3f>(i, j);
    put(buf, nv[0]);
    put(buf, nv[1]);
    put(buf, nv[2]);
  }
}

constexpr const char *kConvention =
    "x = X0 + col*pitch, y = Y0 + row*pitch (mm, object grid of DESIGN 1-3), z = height (mm, + toward the camera)";

} // namespace

std::optional<CloudFormat> cloudFormatOf(const std::filesystem::path &file) {
  std::string ext = file.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char ch) { return static_cast<char>(std::tolower(ch)); });
  if (ext == ".ply") return CloudFormat::kPly;
  if (ext == ".pcd") return CloudFormat::kPcd;
  if (ext == ".csv") return CloudFormat::kCsv;
  return std::nullopt;
}

std::string_view cloudFormatName(CloudFormat format) {
  switch (format) {
  case CloudFormat::kPly: return "ply";
  case CloudFormat::kPcd: return "pcd";
  case CloudFormat::kCsv: return "csv";
  }
  return "?";
}

size_t countCloudPoints(const Result &result, const CloudOptions &options) {
  checkResult(result, options);
  return countIn(result, static_cast<float>(options.minConfidence));
}

size_t writePly(std::ostream &out, const Result &r, const CloudOptions &o) {
  const Fields f = checkResult(r, o);
  const float minConf = static_cast<float>(o.minConfidence);
  const size_t n = countIn(r, minConf);
  const Grid &g = r.grid;
  out << "ply\nformat binary_little_endian 1.0\n"
      << "comment ici-export: " << kConvention << "\n"
      << "comment " << gridComment(g) << "\n"
      << "comment min_confidence " << formatDouble(o.minConfidence) << "\n"
      << "element vertex " << n << "\n"
      << "property float x\nproperty float y\nproperty float z\nproperty float confidence\n";
  if (f.intensity) out << "property uchar intensity\n";
  if (f.normals) out << "property float nx\nproperty float ny\nproperty float nz\n";
  out << "end_header\n";
  std::vector<char> buf;
  for (int i = 0; i < g.height; ++i) {
    const float *h = r.height.ptr<float>(i);
    const float *c = r.confidence.ptr<float>(i);
    const float y = static_cast<float>(g.yOf(i));
    for (int j = 0; j < g.width; ++j) {
      if (!exported(h[j], c[j], minConf)) continue;
      putPoint<uint8_t>(buf, r, f, i, j, y);
    }
    flushRow(out, buf);
  }
  return n;
}

size_t writePcd(std::ostream &out, const Result &r, const CloudOptions &o) {
  const Fields f = checkResult(r, o);
  const float minConf = static_cast<float>(o.minConfidence);
  const Grid &g = r.grid;
  std::string fields = "x y z confidence", sizes = "4 4 4 4", types = "F F F F", counts = "1 1 1 1";
  if (f.intensity) {
    fields += " intensity";
    sizes += " 4";
    types += " F";
    counts += " 1";
  }
  if (f.normals) {
    fields += " normal_x normal_y normal_z";
    sizes += " 4 4 4";
    types += " F F F";
    counts += " 1 1 1";
  }
  const size_t points = static_cast<size_t>(g.width) * static_cast<size_t>(g.height);
  out << "# .PCD v0.7 - Point Cloud Data file format\n"
      << "# ici-export: organized, row-major; " << kConvention << "; NaN where unknown\n"
      << "# " << gridComment(g) << "\n"
      << "# min_confidence " << formatDouble(o.minConfidence) << "\n"
      << "VERSION 0.7\nFIELDS " << fields << "\nSIZE " << sizes << "\nTYPE " << types << "\nCOUNT " << counts << "\n"
      << "WIDTH " << g.width << "\nHEIGHT " << g.height << "\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS " << points
      << "\nDATA binary\n";
  constexpr float kNan = std::numeric_limits<float>::quiet_NaN();
  const int perPoint = 4 + (f.intensity ? 1 : 0) + (f.normals ? 3 : 0);
  std::vector<char> buf;
  size_t n = 0;
  for (int i = 0; i < g.height; ++i) {
    const float *h = r.height.ptr<float>(i);
    const float *c = r.confidence.ptr<float>(i);
    const float y = static_cast<float>(g.yOf(i));
    for (int j = 0; j < g.width; ++j) {
      if (!exported(h[j], c[j], minConf)) {
        for (int k = 0; k < perPoint; ++k) put(buf, kNan);
        continue;
      }
      ++n;
      putPoint<float>(buf, r, f, i, j, y);
    }
    flushRow(out, buf);
  }
  return n;
}

size_t writeCsv(std::ostream &out, const Result &r, const CloudOptions &o) {
  const Fields f = checkResult(r, o);
  const float minConf = static_cast<float>(o.minConfidence);
  const Grid &g = r.grid;
  out << "x_mm,y_mm,z_mm,confidence";
  if (f.intensity) out << ",intensity";
  if (f.normals) out << ",nx,ny,nz";
  out << "\n";
  std::string line;
  char num[64];
  auto addFloat = [&](float v) {
    const auto res = std::to_chars(num, num + sizeof num, v);
    line.append(num, res.ptr);
  };
  size_t n = 0;
  for (int i = 0; i < g.height; ++i) {
    const float *h = r.height.ptr<float>(i);
    const float *c = r.confidence.ptr<float>(i);
    const std::string y = formatDouble(g.yOf(i));
    for (int j = 0; j < g.width; ++j) {
      if (!exported(h[j], c[j], minConf)) continue;
      ++n;
      line += formatDouble(g.xOf(j));
      line += ',';
      line += y;
      line += ',';
      addFloat(h[j]);
      line += ',';
      addFloat(c[j]);
      if (f.intensity) {
        line += ',';
        line += std::to_string(r.texture.ptr<uint8_t>(i)[j]);
      }
      if (f.normals) {
        const cv::Vec3f nv = r.normals.at<cv::Vec3f>(i, j);
        for (int k = 0; k < 3; ++k) {
          line += ',';
          addFloat(nv[k]);
        }
      }
      line += '\n';
    }
    out.write(line.data(), static_cast<std::streamsize>(line.size()));
    if (!out) throw std::runtime_error("point cloud: writing the stream failed");
    line.clear();
  }
  return n;
}

size_t writeCloud(std::ostream &out, CloudFormat format, const Result &result, const CloudOptions &options) {
  switch (format) {
  case CloudFormat::kPly: return writePly(out, result, options);
  case CloudFormat::kPcd: return writePcd(out, result, options);
  case CloudFormat::kCsv: return writeCsv(out, result, options);
  }
  throw std::invalid_argument("point cloud: unknown format");
}

size_t exportCloud(const std::filesystem::path &file, const Result &result, const CloudOptions &options) {
  const auto format = cloudFormatOf(file);
  if (!format)
    throw std::invalid_argument(file.string() + ": unknown point cloud extension '" + file.extension().string() +
                                "' (expected .ply, .pcd or .csv)");
  checkResult(result, options); // before any file exists
  static std::atomic<unsigned> counter{0};
  const auto dir = file.has_parent_path() ? file.parent_path() : std::filesystem::path(".");
  const auto tmp = dir / ("." + file.filename().string() + ".tmp." + std::to_string(::getpid()) + "." +
                          std::to_string(counter.fetch_add(1)));
  try {
    size_t n = 0;
    {
      std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
      if (!out) throw std::runtime_error("cannot create " + tmp.string() + ": " + std::strerror(errno));
      n = writeCloud(out, *format, result, options);
      out.close();
      if (!out) throw std::runtime_error("cannot write " + tmp.string());
    }
    const int fd = ::open(tmp.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0 || ::fsync(fd) != 0) {
      const int err = errno;
      if (fd >= 0) ::close(fd);
      throw std::runtime_error("cannot sync " + tmp.string() + ": " + std::strerror(err));
    }
    ::close(fd);
    std::filesystem::rename(tmp, file);
    return n;
  } catch (...) {
    std::error_code ec;
    std::filesystem::remove(tmp, ec);
    throw;
  }
}

} // namespace ici
