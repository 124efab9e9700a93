#pragma once
// Files made durable together: add() writes each under a temporary name in its directory and starts its
// writeback, commit() fsyncs them all and only then renames each to its final name, in the order added.
// The guarantee is writeFileAtomic's with Durability::kSync (a file under its final name was fsynced
// before the rename; no reader ever sees a truncated file), for a dozen files at the cost of about one
// journal commit instead of one each: the writeback of all is under way before the first fsync, which
// commits the journal for all of them, so the later ones find little left to wait for.
// A batch that is destroyed without commit() (an exception) removes its temporary files.
//
// Thread-bound: one thread uses a batch. Throws std::runtime_error naming the file on any failure.

#include <filesystem>
#include <string_view>
#include <vector>

#include <opencv2/core.hpp>

namespace ici {

class FileBatch {
public:
  FileBatch() = default;
  FileBatch(const FileBatch &) = delete;
  FileBatch &operator=(const FileBatch &) = delete;
  ~FileBatch();

  void add(const std::filesystem::path &path, std::string_view bytes);
  // A raster, encoded as writeImageAtomic does (encodeImage).
  void addImage(const std::filesystem::path &path, const cv::Mat &image);
  void commit();

private:
  struct Pending {
    std::filesystem::path tmp, path;
    int fd = -1;
  };
  void discard() noexcept;
  std::vector<Pending> pending_;
};

} // namespace ici
