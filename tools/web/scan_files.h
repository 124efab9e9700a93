#pragma once
// Which files of a recent scan's result directory ici-web serves, and how: the result's own files
// (DESIGN §3), its preview (preview.png; drawn on first request when the result has none) and its
// point cloud (<scan id>.ply, written on first request). Reentrant: concurrent first requests each
// write a temporary file and rename it into place.

#include <filesystem>
#include <string>

namespace ici::web {

struct ScanFile {
  std::filesystem::path path;
  std::string mime;
  std::string attachment; // file name to download as, or "" to show inline
  int status = 200;
  std::string error; // what is wrong, when status != 200
};

// dir: the scan's result directory; id: its scan id; file: the name asked for.
ScanFile scanFile(const std::filesystem::path &dir, const std::string &id, const std::string &file);

} // namespace ici::web
