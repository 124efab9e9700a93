#include "tools/web/web_server.h"

#include <httplib.h>

#include <condition_variable>
#include <deque>
#include <fstream>
#include <functional>
#include <mutex>
#include <stdexcept>
#include <vector>

#include <fmt/format.h>

#include "drivers/dds/sample_check.h"
#include "tools/web/page_html.h" // generated from tools/web/page.html
#include "tools/web/scan_files.h"

namespace ici::web {

namespace {

// httplib's ThreadPool with a bounded queue: when maxQueued connections wait for a worker, enqueue()
// (the accept thread) waits too, so memory stays bounded however many clients connect.
class BoundedPool : public httplib::TaskQueue {
public:
  BoundedPool(size_t threads, size_t maxQueued) : maxQueued_(maxQueued) {
    for (size_t i = 0; i < threads; ++i) threads_.emplace_back([this] { work(); });
  }
  ~BoundedPool() override = default;
  void enqueue(std::function<void()> fn) override {
    std::unique_lock lock(mutex_);
    room_.wait(lock, [&] { return shutdown_ || queue_.size() < maxQueued_; });
    queue_.push_back(std::move(fn)); // after shutdown too: the task closes its socket
    work_.notify_one();
  }
  void shutdown() override {
    {
      std::lock_guard lock(mutex_);
      shutdown_ = true;
    }
    work_.notify_all();
    room_.notify_all();
    for (auto &t : threads_) t.join();
  }

private:
  void work() {
    for (;;) {
      std::function<void()> fn;
      {
        std::unique_lock lock(mutex_);
        work_.wait(lock, [&] { return shutdown_ || !queue_.empty(); });
        if (queue_.empty()) return; // shut down and drained
        fn = std::move(queue_.front());
        queue_.pop_front();
      }
      room_.notify_one();
      fn();
    }
  }
  size_t maxQueued_;
  std::mutex mutex_;
  std::condition_variable work_, room_;
  std::deque<std::function<void()>> queue_;
  std::vector<std::thread> threads_;
  bool shutdown_ = false;
};

struct Stream {
  uint64_t cursor = 0;
  bool started = false;
  std::vector<Message> out;
};

const Message &keepAlive() {
  static const Message m = std::make_shared<const std::string>(": keep-alive\n\n");
  return m;
}

} // namespace

WebServer::WebServer(const WebConfig &c, LiveView &view)
    : c_(c), view_(view), server_(std::make_unique<httplib::Server>()) {
  const size_t clients = static_cast<size_t>(c_.maxClients);
  server_->new_task_queue = [clients] { return new BoundedPool(2 * clients + 4, 4 * clients); };
  const auto deadline = std::chrono::duration<double>(c_.clientDeadlineS);
  const auto us = std::chrono::duration_cast<std::chrono::microseconds>(deadline);
  server_->set_read_timeout(us.count() / 1000000, us.count() % 1000000);
  server_->set_write_timeout(us.count() / 1000000, us.count() % 1000000);
  server_->set_keep_alive_timeout(std::max<time_t>(1, static_cast<time_t>(c_.clientDeadlineS)));
  server_->set_keep_alive_max_count(100);
  server_->set_payload_max_length(64 * 1024); // GET only: nothing to upload
  // Accepted sockets inherit the listener's send buffer: a fixed 256 KiB per connection (no autotuning
  // to megabytes), so a browser that stops reading blocks a write soon and meets the deadline. No
  // SO_REUSEPORT: a second ici-web on the same port must fail to bind, not share it.
  server_->set_socket_options([](socket_t sock) {
    const int yes = 1, sendBuffer = 256 * 1024;
    setsockopt(sock, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof yes);
    setsockopt(sock, SOL_SOCKET, SO_SNDBUF, &sendBuffer, sizeof sendBuffer);
  });
  routes();
}

WebServer::~WebServer() { stop(); }

void WebServer::routes() {
  httplib::Server &s = *server_;
  s.set_post_routing_handler([this](const httplib::Request &, httplib::Response &res) {
    ++view_.counters().requests;
    res.set_header("X-Content-Type-Options", "nosniff");
  });
  s.Get("/", [](const httplib::Request &, httplib::Response &res) {
    res.set_content(kPageHtml, "text/html; charset=utf-8");
    res.set_header("Cache-Control", "no-cache");
  });
  s.Get("/api/status", [this](const httplib::Request &, httplib::Response &res) {
    res.set_content(view_.statusJson(), "application/json");
  });
  s.Get("/api/scans", [this](const httplib::Request &, httplib::Response &res) {
    res.set_content(view_.scansJson(), "application/json");
  });
  s.Get("/metrics", [this](const httplib::Request &, httplib::Response &res) {
    res.set_content(view_.metricsText(), "text/plain; version=0.0.4; charset=utf-8");
  });
  s.Get("/events", [this](const httplib::Request &, httplib::Response &res) {
    WebCounters &n = view_.counters();
    if (++n.streamsOpen > static_cast<uint64_t>(c_.maxClients)) {
      --n.streamsOpen;
      ++n.streamsRefused;
      res.status = 503;
      res.set_header("Retry-After", "5");
      res.set_content(fmt::format("ici-web: {} live clients already (max_clients)\n", c_.maxClients), "text/plain");
      return;
    }
    ++n.streamsServed;
    res.set_header("Cache-Control", "no-cache");
    auto st = std::make_shared<Stream>();
    res.set_chunked_content_provider(
        "text/event-stream",
        [this, st](size_t, httplib::DataSink &sink) {
          if (!st->started) {
            view_.snapshot(st->out, st->cursor);
            st->started = true;
          } else if (!view_.next(st->cursor, st->out, std::chrono::milliseconds(1000))) {
            if (view_.stopped()) {
              sink.done();
              return true;
            }
            st->out.clear(); // fell behind the window: start over
            view_.snapshot(st->out, st->cursor);
          }
          if (st->out.empty()) st->out.push_back(keepAlive());
          for (const Message &m : st->out) {
            if (!sink.write(m->data(), m->size())) {
              ++view_.counters().streamsDropped;
              return false;
            }
          }
          st->out.clear();
          return true;
        },
        [this](bool) { --view_.counters().streamsOpen; });
  });
  // A recent scan's files: /scans/<id>/preview.png, /scans/<id>/<id>.ply and the result's own files.
  s.Get(R"(/scans/([A-Za-z0-9_.-]+)/([A-Za-z0-9_.-]+))", [this](const httplib::Request &req, httplib::Response &res) {
    const std::string id = req.matches[1], file = req.matches[2];
    const auto scan = dds::plainName(id) ? view_.recentScan(id) : std::nullopt;
    if (!scan) {
      res.status = 404;
      res.set_content("ici-web: no recent scan '" + id + "'\n", "text/plain");
      return;
    }
    const ScanFile f = scanFile(scan->dir, id, file);
    if (!f.error.empty()) {
      res.status = f.status;
      res.set_content("ici-web: " + f.error + "\n", "text/plain");
      return;
    }
    auto in = std::make_shared<std::ifstream>(f.path, std::ios::binary);
    if (!*in) {
      res.status = 404;
      res.set_content("ici-web: cannot read " + file + "\n", "text/plain");
      return;
    }
    if (!f.attachment.empty()) res.set_header("Content-Disposition", "attachment; filename=\"" + f.attachment + "\"");
    res.set_content_provider(static_cast<size_t>(std::filesystem::file_size(f.path)), f.mime,
                             [in](size_t offset, size_t length, httplib::DataSink &sink) {
                               char buf[1 << 16];
                               in->seekg(static_cast<std::streamoff>(offset));
                               in->read(buf, static_cast<std::streamsize>(std::min(length, sizeof buf)));
                               const std::streamsize got = in->gcount();
                               return got > 0 && sink.write(buf, static_cast<size_t>(got));
                             });
  });
}

void WebServer::start() {
  if (!server_->bind_to_port(c_.bind, c_.port))
    throw std::runtime_error(
        fmt::format("cannot listen on {}:{} (bind, port): in use or not an address of this host", c_.bind, c_.port));
  thread_ = std::thread([this] { server_->listen_after_bind(); });
}

void WebServer::stop() {
  if (!thread_.joinable()) return;
  view_.stop();
  server_->stop();
  thread_.join();
}

} // namespace ici::web
