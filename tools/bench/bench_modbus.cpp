// bench_modbus: Modbus TCP round-trip latency against a running icid (scripts/bench-modbus.sh,
// docs/performance.md). Reads input registers at a fixed rate, or back to back, over one connection and
// reports the round-trip distribution as one JSON line on stdout and in words on stderr.
//
// Not a Google Benchmark target: it measures a server in another process, so it runs outside ctest
// and outside bench_* harnesses; it is built by default so the script never waits for a build.

#include <signal.h>
#include <time.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <modbus.h>

namespace {

constexpr const char *kUsage = R"(usage: bench_modbus [options]

Reads N input registers from a Modbus TCP server (icid) over one connection, at a fixed rate or back to
back, timing each round trip on CLOCK_MONOTONIC; prints p50/p90/p99/max and the count as one JSON line
on stdout and in words on stderr. Runs for --duration seconds, or until SIGINT/SIGTERM. Failed requests
are counted (and the connection re-opened when it broke), never fatal.

options:
  --host A          server address (default 127.0.0.1)
  --port N          server port (default 1502)
  --address A       first input register (default 0)
  --registers N     registers per read, 1..125 (default 14: DESIGN's input 0..13)
  --hz F            reads per second on a fixed schedule; 0 = back to back (default 100)
  --duration S      seconds to run; 0 = until a signal (default 0)
  --command V       before polling, write V to holding 0 (1 start, 2 stop, 3 abort, 4 reset); a refused
                    write exits 1 at once
  --until-idle      stop once input 0 (state) reads 0 idle (exit 0) or 3 fault (exit 3); with
                    --command 1 this runs one scan to its end
  --timeout-ms T    response timeout per request (default 1000)
  --samples FILE    also write every round trip, in µs, one a line in the order measured
  -h, --help        this text

Exit status: 0 done, 1 could not connect or the command was refused, 2 usage error, 3 the daemon went to
fault (--until-idle).
)";

constexpr int kExitOk = 0;
constexpr int kExitFailed = 1;
constexpr int kExitUsage = 2;
constexpr int kExitFault = 3;

constexpr uint16_t kStateIdle = 0;
constexpr uint16_t kStateFault = 3;
constexpr int kMaxRegisters = 125; // Modbus spec: FC 4 quantity
constexpr int64_t kNsPerS = 1'000'000'000;
constexpr int64_t kReconnectPauseNs = 100'000'000; // between attempts, so a dead server is not hammered

volatile sig_atomic_t gStop = 0;

void onSignal(int) { gStop = 1; }

int64_t monotonicNs() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return int64_t{ts.tv_sec} * kNsPerS + ts.tv_nsec;
}

void sleepUntilNs(int64_t deadlineNs) {
  const timespec ts{static_cast<time_t>(deadlineNs / kNsPerS), static_cast<long>(deadlineNs % kNsPerS)};
  // EINTR (a signal): return early; the caller checks gStop.
  (void)clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr);
}

struct Options {
  std::string host = "127.0.0.1";
  int port = 1502;
  int address = 0;
  int registers = 14;
  double hz = 100.0;
  double durationS = 0.0;
  std::optional<int> command;
  bool untilIdle = false;
  int timeoutMs = 1000;
  std::string samplesPath; // empty: none
};

template <typename T> bool parseNumber(std::string_view text, T *out) {
  const char *b = text.data(), *e = text.data() + text.size();
  const auto r = std::from_chars(b, e, *out);
  return b != e && r.ec == std::errc() && r.ptr == e;
}

// Empty on success, else what is wrong with the command line.
std::string parseOptions(int argc, char **argv, Options *o, bool *help) {
  for (int i = 1; i < argc; ++i) {
    const std::string_view a = argv[i];
    if (a == "-h" || a == "--help") {
      *help = true;
      return {};
    }
    if (a == "--until-idle") {
      o->untilIdle = true;
      continue;
    }
    if (i + 1 >= argc) return std::string(a) + " needs a value (or is unknown)";
    const std::string_view v = argv[++i];
    auto bad = [&](const char *expected) { return std::string(a) + " " + std::string(v) + ": expected " + expected; };
    int n = 0;
    double x = 0;
    if (a == "--host") {
      o->host = v;
    } else if (a == "--port") {
      if (!parseNumber(v, &n) || n < 1 || n > 65535) return bad("a port 1..65535");
      o->port = n;
    } else if (a == "--address") {
      if (!parseNumber(v, &n) || n < 0 || n > 65535) return bad("an address 0..65535");
      o->address = n;
    } else if (a == "--registers") {
      if (!parseNumber(v, &n) || n < 1 || n > kMaxRegisters) return bad("a count 1..125");
      o->registers = n;
    } else if (a == "--hz") {
      if (!parseNumber(v, &x) || !(x >= 0) || x > 1e6) return bad("a rate 0..1e6 (0 = back to back)");
      o->hz = x;
    } else if (a == "--duration") {
      if (!parseNumber(v, &x) || !(x >= 0) || x > 86400) return bad("seconds 0..86400 (0 = until a signal)");
      o->durationS = x;
    } else if (a == "--command") {
      if (!parseNumber(v, &n) || n < 1 || n > 4) return bad("a command 1..4");
      o->command = n;
    } else if (a == "--samples") {
      o->samplesPath = v;
    } else if (a == "--timeout-ms") {
      if (!parseNumber(v, &n) || n < 1 || n > 600000) return bad("milliseconds 1..600000");
      o->timeoutMs = n;
    } else {
      return "unknown option " + std::string(a);
    }
  }
  return {};
}

// One libmodbus TCP connection; owns the context.
class Connection {
public:
  explicit Connection(const Options &o) : ctx_(modbus_new_tcp(o.host.c_str(), o.port)) {
    if (ctx_) modbus_set_response_timeout(ctx_, static_cast<uint32_t>(o.timeoutMs / 1000),
                                          static_cast<uint32_t>(o.timeoutMs % 1000) * 1000);
  }
  ~Connection() {
    if (!ctx_) return;
    modbus_close(ctx_);
    modbus_free(ctx_);
  }
  Connection(const Connection &) = delete;
  Connection &operator=(const Connection &) = delete;

  [[nodiscard]] bool valid() const { return ctx_ != nullptr; }
  [[nodiscard]] bool connected() const { return connected_; }
  bool connect() {
    if (connected_) return true;
    connected_ = modbus_connect(ctx_) == 0;
    return connected_;
  }
  // After a failed request: an exception reply leaves the connection as it was; anything else (reset,
  // closed, timed out, a reply out of step) closes it, so the next request starts on a fresh one.
  void afterError(int err) {
    if (err >= EMBXILFUN && err <= EMBXGTAR) return;
    modbus_close(ctx_);
    connected_ = false;
  }
  [[nodiscard]] modbus_t *ctx() const { return ctx_; }

private:
  modbus_t *ctx_;
  bool connected_ = false;
};

struct Summary {
  uint64_t count = 0;
  uint64_t errors = 0;
  uint64_t reconnects = 0;
  uint64_t late = 0; // ticks started after their slot had passed (the client fell behind its schedule)
  double elapsedS = 0;
  double minUs = 0, p50Us = 0, p90Us = 0, p99Us = 0, maxUs = 0, meanUs = 0;
};

// Nearest-rank percentile of sorted samples (ns) in µs.
double percentileUs(const std::vector<int64_t> &sorted, double q) {
  if (sorted.empty()) return 0;
  const auto rank = static_cast<size_t>(std::ceil(q * static_cast<double>(sorted.size())));
  return static_cast<double>(sorted[std::clamp<size_t>(rank, 1, sorted.size()) - 1]) / 1e3;
}

// Fills s's count and distribution; sorts roundTripsNs.
void summarise(std::vector<int64_t> &roundTripsNs, Summary *s) {
  std::sort(roundTripsNs.begin(), roundTripsNs.end());
  s->count = roundTripsNs.size();
  if (roundTripsNs.empty()) return;
  double sum = 0;
  for (const int64_t ns : roundTripsNs) sum += static_cast<double>(ns);
  s->meanUs = sum / static_cast<double>(s->count) / 1e3;
  s->minUs = static_cast<double>(roundTripsNs.front()) / 1e3;
  s->p50Us = percentileUs(roundTripsNs, 0.50);
  s->p90Us = percentileUs(roundTripsNs, 0.90);
  s->p99Us = percentileUs(roundTripsNs, 0.99);
  s->maxUs = static_cast<double>(roundTripsNs.back()) / 1e3;
}

bool writeSamples(const std::string &path, const std::vector<int64_t> &roundTripsNs) {
  std::FILE *f = std::fopen(path.c_str(), "w");
  if (!f) return false;
  for (const int64_t ns : roundTripsNs) std::fprintf(f, "%.1f\n", static_cast<double>(ns) / 1e3);
  return std::fclose(f) == 0;
}

void report(const Options &o, const Summary &s, const char *ended) {
  std::printf("{\"host\":\"%s\",\"port\":%d,\"address\":%d,\"registers\":%d,\"hz\":%g,\"elapsed_s\":%.3f,"
              "\"count\":%llu,\"errors\":%llu,\"reconnects\":%llu,\"late\":%llu,\"min_us\":%.1f,\"p50_us\":%.1f,"
              "\"p90_us\":%.1f,\"p99_us\":%.1f,\"max_us\":%.1f,\"mean_us\":%.1f,\"ended\":\"%s\"}\n",
              o.host.c_str(), o.port, o.address, o.registers, o.hz, s.elapsedS,
              static_cast<unsigned long long>(s.count), static_cast<unsigned long long>(s.errors),
              static_cast<unsigned long long>(s.reconnects), static_cast<unsigned long long>(s.late), s.minUs,
              s.p50Us, s.p90Us, s.p99Us, s.maxUs, s.meanUs, ended);
  std::fflush(stdout);
  char rate[32] = "back to back";
  if (o.hz > 0) std::snprintf(rate, sizeof rate, "%g Hz", o.hz);
  std::fprintf(stderr,
               "bench_modbus: %llu reads of %d input registers from %d at %s in %.2f s (%s): round trip p50 %.1f µs, "
               "p90 %.1f µs, p99 %.1f µs, max %.1f µs; %llu errors, %llu reconnects, %llu late ticks\n",
               static_cast<unsigned long long>(s.count), o.registers, o.address,
               rate, s.elapsedS, ended, s.p50Us,
               s.p90Us, s.p99Us, s.maxUs, static_cast<unsigned long long>(s.errors),
               static_cast<unsigned long long>(s.reconnects), static_cast<unsigned long long>(s.late));
}

} // namespace

int main(int argc, char **argv) {
  Options o;
  bool help = false;
  if (const std::string error = parseOptions(argc, argv, &o, &help); !error.empty()) {
    std::fprintf(stderr, "bench_modbus: %s\n(bench_modbus --help for usage)\n", error.c_str());
    return kExitUsage;
  }
  if (help) {
    std::fputs(kUsage, stdout);
    return kExitOk;
  }
  if (o.untilIdle && o.address != 0) {
    std::fprintf(stderr, "bench_modbus: --until-idle reads the state (input 0): --address must be 0\n");
    return kExitUsage;
  }

  // No SA_RESTART: a signal ends clock_nanosleep at once. libmodbus retries its select() on EINTR, so a
  // request in flight completes first.
  struct sigaction sa{};
  sa.sa_handler = onSignal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);

  Connection conn(o);
  if (!conn.valid()) {
    std::fprintf(stderr, "bench_modbus: %s:%d: %s\n", o.host.c_str(), o.port, modbus_strerror(errno));
    return kExitFailed;
  }
  if (!conn.connect()) {
    std::fprintf(stderr, "bench_modbus: cannot connect to %s:%d: %s\n", o.host.c_str(), o.port, modbus_strerror(errno));
    return kExitFailed;
  }
  if (o.command && modbus_write_register(conn.ctx(), 0, static_cast<uint16_t>(*o.command)) != 1) {
    std::fprintf(stderr, "bench_modbus: writing %d to holding 0 failed: %s\n", *o.command, modbus_strerror(errno));
    return kExitFailed;
  }

  // Preallocated so that the loop does not allocate on the schedule it times (until a run outlasts it).
  const double expected = o.durationS > 0 && o.hz > 0 ? o.durationS * o.hz * 1.1 : 1e6;
  std::vector<int64_t> roundTripsNs;
  roundTripsNs.reserve(static_cast<size_t>(std::min(expected, 1e7)));
  std::vector<uint16_t> registers(static_cast<size_t>(o.registers));

  Summary s;
  const char *ended = "signal";
  int rc = kExitOk;
  const int64_t periodNs = o.hz > 0 ? static_cast<int64_t>(std::llround(1e9 / o.hz)) : 0;
  const int64_t startNs = monotonicNs();
  const int64_t endNs = o.durationS > 0 ? startNs + static_cast<int64_t>(o.durationS * 1e9) : INT64_MAX;
  int64_t nextNs = startNs;
  while (!gStop) {
    if (periodNs > 0) {
      sleepUntilNs(nextNs);
      if (gStop) break;
    }
    const int64_t t0 = monotonicNs();
    if (t0 >= endNs) {
      ended = "duration";
      break;
    }
    if (periodNs > 0) {
      nextNs += periodNs;
      // Fell behind (the machine was busy): skip the missed slots rather than burst to catch up.
      if (nextNs <= t0) {
        ++s.late;
        nextNs = t0 + periodNs;
      }
    }
    if (!conn.connected()) {
      if (!conn.connect()) {
        ++s.errors;
        if (periodNs == 0) sleepUntilNs(t0 + kReconnectPauseNs);
        continue;
      }
      ++s.reconnects;
    }
    const int64_t sentNs = monotonicNs();
    const int n = modbus_read_input_registers(conn.ctx(), o.address, o.registers, registers.data());
    const int64_t doneNs = monotonicNs();
    if (n != o.registers) {
      ++s.errors;
      conn.afterError(errno);
      continue;
    }
    roundTripsNs.push_back(doneNs - sentNs);
    if (o.untilIdle && (registers[0] == kStateIdle || registers[0] == kStateFault)) {
      ended = registers[0] == kStateIdle ? "idle" : "fault";
      rc = registers[0] == kStateIdle ? kExitOk : kExitFault;
      break;
    }
  }
  s.elapsedS = static_cast<double>(monotonicNs() - startNs) / 1e9;
  if (!o.samplesPath.empty() && !writeSamples(o.samplesPath, roundTripsNs)) {
    std::fprintf(stderr, "bench_modbus: cannot write %s: %s\n", o.samplesPath.c_str(), std::strerror(errno));
    rc = kExitFailed;
  }
  summarise(roundTripsNs, &s);
  report(o, s, ended);
  return rc;
}
