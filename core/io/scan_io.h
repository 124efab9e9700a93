#pragma once
// Reading and writing ici-scan/1 directories (DESIGN §2) and result directories (DESIGN §3).
// This is the format boundary: it may use yaml-cpp and OpenCV imgcodecs, which the measurement
// core (ici_core) does not. Classes here are thread-bound unless noted.

#include <cstdint>
#include <filesystem>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include <opencv2/core.hpp>

#include "core/scan.h"

namespace ici {

// Malformed input. what() reads "FILE:LINE: FIELD: what is wrong (expected ...)".
class FormatError : public std::runtime_error {
public:
  using std::runtime_error::runtime_error;
};

// Hard bounds applied before any allocation so a hostile file cannot make us allocate absurd amounts.
inline constexpr int kMaxSensorSide = 16384;
inline constexpr size_t kMaxFrames = 10'000'000;               // rows of frames.csv
inline constexpr uintmax_t kMaxScanYamlBytes = 1u << 20;       // scan.yaml, extension blocks included
inline constexpr uintmax_t kMaxFramesCsvBytes = 1024ull << 20; // frames.csv

// A recorded scan opened for streaming: the metadata and frame table are read at open(); pixels are
// read one frame at a time by readFrame().
class ScanReader {
public:
  // Throws FormatError naming file, line and field.
  explicit ScanReader(const std::filesystem::path &dir);

  [[nodiscard]] const ScanInfo &info() const { return info_; }
  [[nodiscard]] const std::vector<FrameRecord> &frames() const { return frames_; }
  [[nodiscard]] const std::filesystem::path &dir() const { return dir_; }

  // Path of the PNG of a frame: frames/NNNNNN.png.
  [[nodiscard]] std::filesystem::path framePath(int64_t index) const;

  // Reads one frame as stored (CV_8UC1 or CV_16UC1). Safe to call from several threads at once. Throws FormatError when
  // the file is missing, not grayscale, or its size or depth disagree with scan.yaml.
  [[nodiscard]] cv::Mat readFrame(const FrameRecord &rec) const;

private:
  std::filesystem::path dir_;
  ScanInfo info_;
  std::vector<FrameRecord> frames_;
};

// Parses scan.yaml text. `fileName` is used in error messages only.
ScanInfo parseScanYaml(const std::string &text, const std::string &fileName);
// Parses frames.csv text against an already-parsed ScanInfo (light indices are range-checked).
std::vector<FrameRecord> parseFramesCsv(const std::string &text, const std::string &fileName, const ScanInfo &info);

// Writes an ici-scan/1 directory frame by frame. Files are written under a temporary name and
// renamed when complete, so a crash never leaves a truncated file that looks complete.
class ScanWriter {
public:
  // Creates dir (and dir/frames), writes scan.yaml. `extraYaml` is appended verbatim (e.g. a
  // `simulation:` block); it must be valid YAML mapping entries.
  ScanWriter(const std::filesystem::path &dir, const ScanInfo &info, const std::string &extraYaml = {});
  ~ScanWriter();
  ScanWriter(const ScanWriter &) = delete;
  ScanWriter &operator=(const ScanWriter &) = delete;

  // image: CV_8UC1 or CV_16UC1 matching info.sensor.
  void writeFrame(const FrameRecord &rec, const cv::Mat &image);
  // zlib level of the frames' PNGs (0 = stored, no compression: cheapest to decode); -1 = OpenCV's default.
  void setPngCompression(int level) { pngLevel_ = level; }
  // Writes frames.csv. Called by the destructor if not called explicitly.
  void close();

private:
  std::filesystem::path dir_;
  ScanInfo info_;
  std::vector<FrameRecord> rows_;
  bool closed_ = false;
  int pngLevel_ = -1;
};

std::string formatScanYaml(const ScanInfo &info);

// Writes `bytes` to `path` atomically (temporary file in the same directory, fsync, rename).
void writeFileAtomic(const std::filesystem::path &path, std::string_view bytes);
// Writes a float32 TIFF (1 or 3 channels) or a PNG atomically via OpenCV. Throws std::runtime_error.
// A 3-channel TIFF holds the channels in cv::Mat order (no BGR/RGB swap); readImage() mirrors this.
void writeImageAtomic(const std::filesystem::path &path, const cv::Mat &image);
// Reads a TIFF/PNG, throws FormatError if missing or unreadable.
cv::Mat readImage(const std::filesystem::path &path, int flags = -1 /* IMREAD_UNCHANGED */);

// kSync: fsync before rename (survives power loss). kNoSync: rename only, still never a truncated
// file under the final name after a crash of the process; used for bulk frame data, where an fsync
// per frame would cost more than the recording is worth.
enum class Durability { kSync, kNoSync };
void writeFileAtomic(const std::filesystem::path &path, std::string_view bytes, Durability durability);
// pngLevel: zlib level of a PNG (0..9), or -1 for OpenCV's default.
void writeImageAtomic(const std::filesystem::path &path, const cv::Mat &image, Durability durability, int pngLevel = -1);
// The bytes writeImageAtomic writes for `image` at `path` (its extension picks the format), in a buffer
// kept per thread: valid until the thread's next call. Throws as writeImageAtomic does.
std::string_view encodeImage(const std::filesystem::path &path, const cv::Mat &image, int pngLevel = -1);

// frames/NNNNNN.png under a scan directory (6-digit zero pad, more digits when index >= 10^6).
std::filesystem::path framePathIn(const std::filesystem::path &scanDir, int64_t index);

// The IHDR fields of a PNG file, read without decoding. Throws FormatError if it is not a PNG.
struct PngHeader {
  uint32_t width = 0;
  uint32_t height = 0;
  uint32_t bitDepth = 0;
  uint32_t colorType = 0; // 0 = grayscale
};
PngHeader readPngHeader(const std::filesystem::path &path);
// The same from the file's first bytes (at least the 33 of signature and IHDR); `fileName` is used in
// error messages only.
PngHeader parsePngHeader(const unsigned char *bytes, size_t size, const std::string &fileName);

} // namespace ici
