#include "core/io/file_batch.h"

#include <fcntl.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <stdexcept>
#include <string>

#include "core/io/scan_io.h"

namespace ici {

FileBatch::~FileBatch() { discard(); }

void FileBatch::discard() noexcept {
  for (Pending &p : pending_) {
    if (p.fd >= 0) ::close(p.fd);
    ::unlink(p.tmp.c_str());
  }
  pending_.clear();
}

void FileBatch::add(const std::filesystem::path &path, std::string_view bytes) {
  static std::atomic<unsigned> counter{0};
  // The temporary name writeFileAtomic uses (docs/formats.md): same directory, so rename() is atomic.
  Pending p;
  p.path = path;
  p.tmp = path.parent_path() /
          ("." + path.filename().string() + ".tmp." + std::to_string(::getpid()) + ".b" + std::to_string(counter++));
  p.fd = ::open(p.tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (p.fd < 0) throw std::runtime_error("cannot create " + p.tmp.string() + ": " + std::strerror(errno));
  pending_.push_back(p); // from here on the destructor removes it
  const char *data = bytes.data();
  size_t left = bytes.size();
  while (left > 0) {
    const ssize_t n = ::write(p.fd, data, left);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0)
      throw std::runtime_error("cannot write " + p.tmp.string() + ": " +
                               (n < 0 ? std::strerror(errno) : "no space written"));
    data += n;
    left -= static_cast<size_t>(n);
  }
  // Start the writeback now, without waiting: by commit() it is done or under way for every file. A
  // filesystem that does not support it only loses the head start.
  (void)::sync_file_range(p.fd, 0, 0, SYNC_FILE_RANGE_WRITE);
}

void FileBatch::addImage(const std::filesystem::path &path, const cv::Mat &image) {
  add(path, encodeImage(path, image));
}

void FileBatch::commit() {
  for (Pending &p : pending_) {
    if (::fsync(p.fd) != 0) throw std::runtime_error("cannot fsync " + p.tmp.string() + ": " + std::strerror(errno));
    const int fd = p.fd;
    p.fd = -1;
    if (::close(fd) != 0) throw std::runtime_error("cannot close " + p.tmp.string() + ": " + std::strerror(errno));
  }
  // Every file is on disk: only now does any appear under its final name.
  for (size_t i = 0; i < pending_.size(); ++i) {
    const Pending &p = pending_[i];
    if (::rename(p.tmp.c_str(), p.path.c_str()) != 0) {
      const std::string what =
          "cannot rename " + p.tmp.string() + " to " + p.path.string() + ": " + std::strerror(errno);
      pending_.erase(pending_.begin(), pending_.begin() + static_cast<std::ptrdiff_t>(i)); // renamed: keep
      throw std::runtime_error(what);
    }
  }
  pending_.clear();
}

} // namespace ici
