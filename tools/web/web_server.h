#pragma once
// ici-web's HTTP side (docs/web.md), on cpp-httplib: the page, the JSON API, /metrics, the live event
// stream (server-sent events) and the recent scans' files. Read-only: every route is GET.
// Bounds: at most max_clients live streams (one more is answered 503 at once); worker threads
// 2·max_clients + 4, connections waiting for one at most 4·max_clients (then the accept thread waits,
// and the kernel's backlog holds the rest); every read and write of a connection has the deadline
// client_deadline_s, so a browser that stops reading is dropped and frees its thread (a connection's
// kernel send buffer is 256 KiB, so its writes block soon).
// Thread-safe: start() and stop() from one thread; the handlers run on the worker threads.

#include <memory>
#include <thread>

#include "tools/web/live_view.h"
#include "tools/web/web_config.h"

namespace httplib {
class Server;
}

namespace ici::web {

class WebServer {
public:
  WebServer(const WebConfig &c, LiveView &view);
  ~WebServer();
  WebServer(const WebServer &) = delete;
  WebServer &operator=(const WebServer &) = delete;

  // Binds and serves on its own thread. Throws std::runtime_error naming the address when it cannot bind.
  void start();
  // Ends the streams (view.stop()), stops accepting and joins the threads.
  void stop();

private:
  void routes();
  WebConfig c_;
  LiveView &view_;
  std::unique_ptr<httplib::Server> server_;
  std::thread thread_;
};

} // namespace ici::web
