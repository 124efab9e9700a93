#include "core/io/file_batch.h"

#include <fcntl.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <exception>
#include <mutex>
#include <stdexcept>
#include <string>
#include <utility>

#include <opencv2/core/utility.hpp>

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

void FileBatch::writeTemp(Pending &p, const std::filesystem::path &path, std::string_view bytes) {
  static std::atomic<unsigned> counter{0};
  // The temporary name writeFileAtomic uses (docs/formats.md): same directory, so rename() is atomic.
  Pending q;
  q.path = path;
  q.tmp = path.parent_path() /
          ("." + path.filename().string() + ".tmp." + std::to_string(::getpid()) + ".b" + std::to_string(counter++));
  q.fd = ::open(q.tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (q.fd < 0) throw std::runtime_error("cannot create " + q.tmp.string() + ": " + std::strerror(errno));
  const char *data = bytes.data();
  size_t left = bytes.size();
  while (left > 0) {
    const ssize_t n = ::write(q.fd, data, left);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      const std::string what =
          "cannot write " + q.tmp.string() + ": " + (n < 0 ? std::strerror(errno) : "no space written");
      ::close(q.fd);
      ::unlink(q.tmp.c_str());
      throw std::runtime_error(what);
    }
    data += n;
    left -= static_cast<size_t>(n);
  }
  // Start the writeback now, without waiting: by commit() it is done or under way for every file. A
  // filesystem that does not support it only loses the head start.
  (void)::sync_file_range(q.fd, 0, 0, SYNC_FILE_RANGE_WRITE);
  p = std::move(q);
}

void FileBatch::add(const std::filesystem::path &path, std::string_view bytes) {
  Pending p;
  writeTemp(p, path, bytes);
  pending_.push_back(std::move(p)); // from here on the destructor removes it
}

void FileBatch::addImage(const std::filesystem::path &path, const cv::Mat &image) {
  add(path, encodeImage(path, image));
}

void FileBatch::addImages(const std::vector<std::pair<std::filesystem::path, cv::Mat>> &images) {
  std::vector<Pending> written(images.size());
  std::mutex mutex;
  size_t failedAt = images.size();
  std::exception_ptr failure;
  // encodeImage's buffer is per thread: each raster is written before its thread encodes the next.
  cv::parallel_for_(cv::Range(0, static_cast<int>(images.size())), [&](const cv::Range &range) {
    for (int i = range.start; i < range.end; ++i) {
      const auto &[path, image] = images[static_cast<size_t>(i)];
      try {
        writeTemp(written[static_cast<size_t>(i)], path, encodeImage(path, image));
      } catch (...) {
        const std::lock_guard lock(mutex);
        if (static_cast<size_t>(i) < failedAt) {
          failedAt = static_cast<size_t>(i);
          failure = std::current_exception();
        }
      }
    }
  });
  for (Pending &p : written) {
    if (p.fd >= 0) pending_.push_back(std::move(p));
  }
  if (failure) std::rethrow_exception(failure);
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
