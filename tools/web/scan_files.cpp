#include "tools/web/scan_files.h"

#include <unistd.h>

#include <fstream>
#include <map>
#include <thread>

#include "core/io/cloud_export.h"
#include "core/io/preview.h"
#include "core/io/result_io.h"

namespace ici::web {

namespace {

// A temporary name beside `file`, distinct per process and thread.
std::filesystem::path temporary(const std::filesystem::path &file) {
  return file.parent_path() / (file.filename().string() + ".tmp-" + std::to_string(getpid()) + "-" +
                               std::to_string(std::hash<std::thread::id>{}(std::this_thread::get_id())));
}

// Writes `file` once, from the result in `dir`, with `write(tmp, result)`; "" or what went wrong.
template <class Write>
std::string makeOnce(const std::filesystem::path &dir, const std::filesystem::path &file, Write write) {
  if (std::filesystem::exists(file)) return "";
  const std::filesystem::path tmp = temporary(file);
  try {
    const Result result = readResult(dir);
    write(tmp, result);
    std::filesystem::rename(tmp, file);
    return "";
  } catch (const std::exception &e) {
    std::error_code ec;
    std::filesystem::remove(tmp, ec);
    return e.what();
  }
}

} // namespace

ScanFile scanFile(const std::filesystem::path &dir, const std::string &id, const std::string &file) {
  static const std::map<std::string, std::string> kServed = {
      {"preview.png", "image/png"},      {"height.tiff", "image/tiff"},  {"confidence.tiff", "image/tiff"},
      {"texture.png", "image/png"},      {"normals.tiff", "image/tiff"}, {"result.yaml", "text/plain; charset=utf-8"},
      {"scan.json", "application/json"},
  };
  ScanFile f;
  if (file == id + ".ply") {
    // The point cloud as ici-export writes it (binary PLY, core/io/cloud_export.h), on first request.
    f.path = dir / file;
    f.mime = "application/octet-stream";
    f.attachment = file;
    if (const std::string bad = makeOnce(dir, f.path,
                                         [](const std::filesystem::path &tmp, const Result &r) {
                                           std::ofstream out(tmp, std::ios::binary);
                                           writePly(out, r);
                                           out.close();
                                           if (!out) throw std::runtime_error("cannot write " + tmp.string());
                                         });
        !bad.empty()) {
      f.status = 409;
      f.error = "scan " + id + " has no point cloud: " + bad;
    }
    return f;
  }
  const auto it = kServed.find(file);
  if (it == kServed.end()) {
    f.status = 404;
    f.error = "'" + file + "' is not a file ici-web serves (preview.png, " + id + ".ply, the result's files)";
    return f;
  }
  f.path = dir / file;
  f.mime = it->second;
  if (file != "preview.png") f.attachment = id + "-" + file;
  // A result written without a preview (an earlier run's) gets one drawn on first request.
  if (file == "preview.png" && !std::filesystem::exists(f.path))
    makeOnce(dir, f.path, [](const std::filesystem::path &tmp, const Result &r) { writePreview(tmp, r); });
  if (!std::filesystem::exists(f.path)) {
    f.status = 404;
    f.error = "scan " + id + " has no " + file;
  }
  return f;
}

} // namespace ici::web
