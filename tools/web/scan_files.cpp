#include "tools/web/scan_files.h"

#include <map>

namespace ici::web {

ScanFile scanFile(const std::filesystem::path &dir, const std::string &id, const std::string &file) {
  static const std::map<std::string, std::string> kServed = {
      {"preview.png", "image/png"},      {"height.tiff", "image/tiff"},  {"confidence.tiff", "image/tiff"},
      {"texture.png", "image/png"},      {"normals.tiff", "image/tiff"}, {"result.yaml", "text/plain; charset=utf-8"},
      {"scan.json", "application/json"},
  };
  ScanFile f;
  if (file == id + ".ply") {
    f.status = 501;
    f.error = "PLY export is not built into this ici-web";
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
  if (!std::filesystem::exists(f.path)) {
    f.status = 404;
    f.error = "scan " + id + " has no " + file;
  }
  return f;
}

} // namespace ici::web
