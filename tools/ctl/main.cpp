// ici-ctl [--socket P] [--timeout S] start [--part N] [--recipe R] | stop | abort | reset | status | health
//         | wait-state STATE
// Local control of a running icid over its control socket (DESIGN §6, docs/control.md).

#include <charconv>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "daemon/control/control_client.h"
#include "daemon/control/json.h"

namespace {

constexpr const char *kUsage = R"(usage: ici-ctl [--socket P] [--timeout S] COMMAND

Controls the icid daemon running on this machine through its control socket.

commands:
  start [--part N] [--recipe R]
                      start a scan; N: part id (decimal, 0..4294967295); R: recipe index (0..65535,
                      default 0; docs/modbus.md)
  stop                end the scan; the daemon finishes processing it
  abort               end the scan at once; it is marked failed
  reset               clear a fault
  status              print the daemon's state as JSON (state, scan_id, part_id, frames, dropped, tiles, fault)
  health              print the daemon's health counters as JSON
  wait-state STATE    poll status (10 Hz) until "state" is STATE (idle, scanning, processing, fault)

options:
  --socket P    control socket; default: $ICID_CONTROL_SOCKET if set, else /run/icid/icid.sock if it
                exists, else ./icid.sock if it exists, else /run/icid/icid.sock
  --timeout S   seconds to wait for the daemon (default 5); for wait-state, for the state
  -h, --help    this text

The daemon's JSON reply is printed on stdout. Exit status: 0 done, 1 rejected by the daemon (reason
on stderr), 2 usage error, 3 no daemon answers, 4 wait-state timed out.
)";

constexpr int kExitOk = 0;
constexpr int kExitRejected = 1;
constexpr int kExitUsage = 2;
constexpr int kExitNoDaemon = 3;
constexpr int kExitWaitTimeout = 4;

constexpr const char *kSystemSocket = "/run/icid/icid.sock";
constexpr const char *kLocalSocket = "./icid.sock";
constexpr auto kWaitPollInterval = std::chrono::milliseconds(100);

using Clock = std::chrono::steady_clock;

int usageError(const std::string &message) {
  std::cerr << "ici-ctl: " << message << "\n(ici-ctl --help for usage)\n";
  return kExitUsage;
}

std::filesystem::path defaultSocket() {
  if (const char *env = std::getenv("ICID_CONTROL_SOCKET"); env && *env) return env;
  std::error_code ec;
  if (std::filesystem::exists(kSystemSocket, ec)) return kSystemSocket;
  if (std::filesystem::exists(kLocalSocket, ec)) return kLocalSocket;
  return kSystemSocket; // neither exists: name the production path in the error
}

std::chrono::milliseconds remaining(Clock::time_point deadline) {
  return std::max(std::chrono::milliseconds(0),
                  std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now()));
}

// Sends one request and prints the reply: the exit status of a plain command.
int runCommand(const std::filesystem::path &socket, const std::string &request, std::chrono::milliseconds timeout) {
  const auto deadline = Clock::now() + timeout;
  std::string reply;
  try {
    ici::ControlClient client(socket, timeout);
    reply = client.request(request, remaining(deadline));
  } catch (const ici::ControlError &e) {
    std::cerr << "ici-ctl: " << e.what() << "\n";
    return kExitNoDaemon;
  }
  std::cout << reply << "\n";
  const auto ok = ici::json::member(reply, "ok");
  const auto okValue = ok ? ici::json::ObjectReader::asBool(*ok) : std::nullopt;
  if (!okValue) {
    std::cerr << "ici-ctl: " << socket.string() << " answered something that is not an icid reply\n";
    return kExitNoDaemon;
  }
  if (*okValue) return kExitOk;
  const auto error = ici::json::member(reply, "error");
  const auto text = error ? ici::json::ObjectReader::asString(*error) : std::nullopt;
  std::cerr << "ici-ctl: " << text.value_or("rejected (no reason given)") << "\n";
  return kExitRejected;
}

// Polls status until its state is `target`. A daemon that is not (yet) up is retried until the timeout,
// so scripts can wait for a daemon they just started.
int waitState(const std::filesystem::path &socket, const std::string &target, std::chrono::milliseconds timeout) {
  const auto deadline = Clock::now() + timeout;
  std::optional<ici::ControlClient> client;
  std::optional<std::string> lastReply, lastState;
  std::string lastError;
  while (true) {
    try {
      if (!client) client.emplace(socket, remaining(deadline));
      std::string reply = client->request("status", remaining(deadline));
      const auto state = ici::json::member(reply, "state");
      lastState = state ? ici::json::ObjectReader::asString(*state) : std::nullopt;
      lastReply = std::move(reply);
      if (lastState == target) {
        std::cout << *lastReply << "\n";
        return kExitOk;
      }
    } catch (const ici::ControlError &e) {
      client.reset(); // reconnect next time: the daemon may be restarting
      lastError = e.what();
    }
    const auto left = remaining(deadline);
    if (left.count() == 0) break;
    std::this_thread::sleep_for(std::min(left, std::chrono::milliseconds(kWaitPollInterval)));
  }
  const double seconds = std::chrono::duration<double>(timeout).count();
  if (!lastReply) {
    std::cerr << "ici-ctl: " << lastError << "\n";
    return kExitNoDaemon;
  }
  std::cout << *lastReply << "\n";
  std::cerr << "ici-ctl: state is " << (lastState ? "'" + *lastState + "'" : std::string("unknown")) << ", not '"
            << target << "', after " << seconds << " s\n";
  return kExitWaitTimeout;
}

std::optional<uint32_t> parsePartId(const std::string &s) {
  uint32_t v = 0;
  const auto r = std::from_chars(s.data(), s.data() + s.size(), v, 10);
  if (s.empty() || r.ec != std::errc() || r.ptr != s.data() + s.size()) return std::nullopt;
  return v;
}

std::optional<std::chrono::milliseconds> parseTimeout(const std::string &s) {
  double seconds = 0;
  const auto r = std::from_chars(s.data(), s.data() + s.size(), seconds);
  if (s.empty() || r.ec != std::errc() || r.ptr != s.data() + s.size() || !(seconds > 0) || seconds > 86'400)
    return std::nullopt;
  return std::chrono::milliseconds(static_cast<int64_t>(seconds * 1000.0 + 0.5));
}

} // namespace

int main(int argc, char **argv) {
  std::optional<std::string> socketArg, partArg, recipeArg;
  std::chrono::milliseconds timeout{5000};
  std::vector<std::string> positional;
  for (int i = 1; i < argc; ++i) {
    std::string a = argv[i];
    std::optional<std::string> value;
    // --name=value and --name value
    if (a.rfind("--", 0) == 0 && a.find('=') != std::string::npos) {
      value = a.substr(a.find('=') + 1);
      a = a.substr(0, a.find('='));
    }
    const auto takeValue = [&]() -> std::optional<std::string> {
      if (value) return value;
      if (i + 1 < argc) return std::string(argv[++i]);
      return std::nullopt;
    };
    if ((a == "-h" || a == "--help") && !value) {
      std::cout << kUsage;
      return kExitOk;
    } else if (a == "--socket") {
      socketArg = takeValue();
      if (!socketArg || socketArg->empty()) return usageError("--socket needs a path");
    } else if (a == "--timeout") {
      const auto v = takeValue();
      const auto t = v ? parseTimeout(*v) : std::nullopt;
      if (!t) return usageError("--timeout needs a number of seconds > 0 (got '" + v.value_or("") + "')");
      timeout = *t;
    } else if (a == "--part") {
      partArg = takeValue();
      if (!partArg) return usageError("--part needs a part id");
    } else if (a == "--recipe") {
      recipeArg = takeValue();
      if (!recipeArg) return usageError("--recipe needs a recipe index");
    } else if (a.size() > 1 && a[0] == '-') {
      return usageError("unknown option '" + a + "'");
    } else {
      positional.push_back(a);
    }
  }
  if (positional.empty()) return usageError("no command given");
  const std::string &command = positional[0];
  const std::filesystem::path socket = socketArg ? std::filesystem::path(*socketArg) : defaultSocket();
  if (partArg && command != "start") return usageError("--part goes with start only");
  if (recipeArg && command != "start") return usageError("--recipe goes with start only");

  if (command == "wait-state") {
    if (positional.size() != 2) return usageError("wait-state needs one STATE (idle, scanning, processing, fault)");
    return waitState(socket, positional[1], timeout);
  }
  if (command != "start" && command != "stop" && command != "abort" && command != "reset" && command != "status" &&
      command != "health")
    return usageError("unknown command '" + command + "'");
  if (positional.size() > 1) return usageError(command + ": unexpected argument '" + positional[1] + "'");
  std::string request = command;
  if (partArg) {
    const auto part = parsePartId(*partArg);
    if (!part) return usageError("--part: '" + *partArg + "' is not a part id (decimal integer 0..4294967295)");
    request += " " + std::to_string(*part);
  }
  if (recipeArg) {
    const auto recipe = parsePartId(*recipeArg);
    if (!recipe || *recipe > 0xffff)
      return usageError("--recipe: '" + *recipeArg + "' is not a recipe index (decimal integer 0..65535)");
    request += " recipe=" + std::to_string(*recipe);
  }
  return runCommand(socket, request, timeout);
}
