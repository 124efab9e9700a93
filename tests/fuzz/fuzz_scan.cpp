// libFuzzer target: the ici-scan/1 reader (docs/formats.md, docs/fuzzing.md).
//
// One input holds the three files of a scan, separated by a line "====": scan.yaml, frames.csv, then
// the bytes of one frame's PNG. The in-memory parsers see each part; when scan.yaml and frames.csv
// parse, the parts are also written into a scan directory and read back through ScanReader, its
// readFrame() on the first frame included. Malformed input must end in FormatError; any other exception
// escapes and aborts, and so does a sanitizer report: both are findings.

#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <string_view>

#include "core/io/scan_io.h"

namespace {

constexpr std::string_view kSeparator = "\n====\n";
// readFrame() decodes with OpenCV only up to this many pixels: larger sensors (bounded by kMaxSensorSide
// before anything is allocated) only cost decoding time here.
constexpr long kMaxDecodedPixels = 1 << 16;

// The fuzzer's scan directory, made once per process.
const std::filesystem::path &scanDir() {
  static const std::filesystem::path dir = [] {
    std::string tmpl = (std::filesystem::temp_directory_path() / "fuzz_scan.XXXXXX").string();
    if (::mkdtemp(tmpl.data()) == nullptr) std::abort();
    std::filesystem::create_directories(std::filesystem::path(tmpl) / "frames");
    std::atexit([] {
      std::error_code ec;
      std::filesystem::remove_all(scanDir(), ec);
    });
    return std::filesystem::path(tmpl);
  }();
  return dir;
}

void writeFile(const std::filesystem::path &path, std::string_view bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

} // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  const std::string_view input(reinterpret_cast<const char *>(data), size);
  std::string_view parts[3];
  std::string_view rest = input;
  for (int i = 0; i < 2; ++i) {
    const size_t at = rest.find(kSeparator);
    parts[i] = rest.substr(0, at);
    rest = at == std::string_view::npos ? std::string_view{} : rest.substr(at + kSeparator.size());
  }
  parts[2] = rest;
  const std::string yaml(parts[0]), csv(parts[1]);
  const auto *png = reinterpret_cast<const unsigned char *>(parts[2].data());

  try {
    (void)ici::parsePngHeader(png, parts[2].size(), "frame.png");
  } catch (const ici::FormatError &) {
  }
  ici::ScanInfo info;
  try {
    info = ici::parseScanYaml(yaml, "scan.yaml");
  } catch (const ici::FormatError &) {
    return 0;
  }
  try {
    (void)ici::parseFramesCsv(csv, "frames.csv", info);
  } catch (const ici::FormatError &) {
    return 0;
  }

  const auto &dir = scanDir();
  writeFile(dir / "scan.yaml", yaml);
  writeFile(dir / "frames.csv", csv);
  const ici::ScanReader reader(dir); // parsed above, so it must open
  const ici::FrameRecord &first = reader.frames().front();
  const auto framePath = reader.framePath(first.index);
  writeFile(framePath, parts[2]);
  try {
    if (long{info.sensor.width} * info.sensor.height <= kMaxDecodedPixels) (void)reader.readFrame(first);
  } catch (const ici::FormatError &) {
  }
  std::filesystem::remove(framePath);
  return 0;
}
