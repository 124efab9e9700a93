#pragma once
// A stand-in for systemd's notification socket: binds an AF_UNIX datagram socket at a path, collects
// every message sent to it (sd_notify(3)) with the time it arrived and the sender's pid, and lets a
// test wait for a message. Set NOTIFY_SOCKET=path() in the environment of the process under test
// (in-process for a Notifier unit test, or the real icid binary in an integration test).
//
// Thread-safety: thread-safe. A background thread receives; every public method may be called from
// any thread.

#include <sys/types.h>

#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <filesystem>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

namespace ici::test {

class NotifyListener {
public:
  using Clock = std::chrono::steady_clock;

  struct Message {
    Clock::time_point received;
    std::string text; // the datagram as sent: KEY=VALUE lines separated by '\n'
    pid_t senderPid = 0;
    // Whether one of the lines starts with `prefix` (e.g. "READY=1", "STATUS=").
    [[nodiscard]] bool hasLine(std::string_view prefix) const;
    // The rest of the first line that starts with `key` (e.g. value("STATUS=")), or nullopt.
    [[nodiscard]] std::optional<std::string> value(std::string_view key) const;
  };

  // Binds `socketPath` (replacing a stale socket file there) and starts receiving. Throws
  // std::runtime_error when the path is too long for sockaddr_un or binding fails.
  explicit NotifyListener(std::filesystem::path socketPath);
  ~NotifyListener();
  NotifyListener(const NotifyListener &) = delete;
  NotifyListener &operator=(const NotifyListener &) = delete;

  [[nodiscard]] const std::filesystem::path &path() const { return path_; }

  // Every message so far, in arrival order.
  [[nodiscard]] std::vector<Message> messages() const;
  // Those with a line starting with `prefix`.
  [[nodiscard]] std::vector<Message> matching(std::string_view prefix) const;
  // The first message with a line starting with `prefix`, waiting up to `timeout` for it to arrive.
  [[nodiscard]] std::optional<Message> waitFor(std::string_view prefix, std::chrono::milliseconds timeout) const;
  // Waits until `count` messages match `prefix` and returns them; returns fewer when `timeout` runs
  // out first (compare the size).
  [[nodiscard]] std::vector<Message> waitForCount(std::string_view prefix, std::size_t count,
                                                  std::chrono::milliseconds timeout) const;

private:
  void receive();

  std::filesystem::path path_;
  int fd_ = -1;
  int stopFd_ = -1; // eventfd: wakes the receiver for shutdown
  mutable std::mutex mutex_;
  mutable std::condition_variable arrived_;
  std::vector<Message> messages_; // guarded by mutex_
  std::thread receiver_;
};

} // namespace ici::test
