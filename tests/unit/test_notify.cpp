#include "daemon/notify.h"

#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "tests/support/notify_listener.h"
#include "tests/unit/temp_dir.h"

namespace ici {
namespace {

using namespace std::chrono_literals;
using test::NotifyListener;

constexpr auto kWait = 5s; // generous: only reached when a message is really missing

// Sets (or with nullopt unsets) an environment variable for the scope, restoring the old value.
class ScopedEnv {
public:
  ScopedEnv(const char *name, std::optional<std::string> value) : name_(name) {
    if (const char *old = std::getenv(name)) {
      old_ = old;
    }
    set(value);
  }
  ~ScopedEnv() { set(old_); }
  ScopedEnv(const ScopedEnv &) = delete;
  ScopedEnv &operator=(const ScopedEnv &) = delete;

private:
  void set(const std::optional<std::string> &value) {
    if (value) {
      ::setenv(name_, value->c_str(), 1);
    } else {
      ::unsetenv(name_);
    }
  }
  const char *name_;
  std::optional<std::string> old_;
};

class NotifierTest : public ::testing::Test {
protected:
  test::TempDir dir_{"notify"};
  NotifyListener listener_{dir_.path() / "notify.sock"};
};

TEST_F(NotifierTest, SilentWithoutNotifySocket) {
  {
    const ScopedEnv env("NOTIFY_SOCKET", std::nullopt);
    const Notifier quiet;
    EXPECT_FALSE(quiet.enabled());
    EXPECT_FALSE(quiet.ready());
    EXPECT_FALSE(quiet.status("nobody hears this"));
    EXPECT_FALSE(quiet.watchdog());
    EXPECT_FALSE(quiet.stopping());
  }
  // Datagrams on one socket arrive in order: if the marker is the first message, none came before.
  const ScopedEnv env("NOTIFY_SOCKET", listener_.path().string());
  const Notifier loud;
  EXPECT_TRUE(loud.enabled());
  EXPECT_TRUE(loud.status("marker"));
  ASSERT_TRUE(listener_.waitFor("STATUS=marker", kWait));
  const auto all = listener_.messages();
  ASSERT_EQ(all.size(), 1u);
  EXPECT_EQ(all[0].text, "STATUS=marker");
}

TEST_F(NotifierTest, EachCallArrivesWithItsText) {
  const ScopedEnv env("NOTIFY_SOCKET", listener_.path().string());
  const Notifier n;
  EXPECT_TRUE(n.ready());
  EXPECT_TRUE(n.status("scanning part 7"));
  EXPECT_TRUE(n.watchdog());
  EXPECT_TRUE(n.extendTimeout(2500ms));
  EXPECT_TRUE(n.readyWithStatus("idle"));
  EXPECT_TRUE(n.stopping());
  const auto got = listener_.waitForCount("", 6, kWait);
  ASSERT_EQ(got.size(), 6u);
  EXPECT_EQ(got[0].text, "READY=1");
  EXPECT_EQ(got[1].text, "STATUS=scanning part 7");
  EXPECT_EQ(got[2].text, "WATCHDOG=1");
  EXPECT_EQ(got[3].text, "EXTEND_TIMEOUT_USEC=2500000");
  EXPECT_TRUE(got[4].hasLine("READY=1"));
  EXPECT_EQ(got[4].value("STATUS="), "idle");
  EXPECT_EQ(got[5].text, "STOPPING=1");
  for (const auto &m : got) {
    EXPECT_EQ(m.senderPid, ::getpid()) << "NotifyAccess=main accepts only the main pid: " << m.text;
  }
}

TEST_F(NotifierTest, StatusCannotForgeOtherLines) {
  const ScopedEnv env("NOTIFY_SOCKET", listener_.path().string());
  const Notifier n;
  EXPECT_TRUE(n.status("camera lost\nREADY=1\tMAINPID=1"));
  const auto m = listener_.waitFor("STATUS=", kWait);
  ASSERT_TRUE(m);
  EXPECT_EQ(m->text, "STATUS=camera lost READY=1 MAINPID=1");
  EXPECT_FALSE(m->hasLine("READY=1"));
}

TEST_F(NotifierTest, ConcurrentCallersAllArrive) {
  const ScopedEnv env("NOTIFY_SOCKET", listener_.path().string());
  const Notifier n;
  constexpr int kThreads = 4;
  constexpr int kEach = 50;
  std::vector<std::thread> threads;
  for (int t = 0; t < kThreads; ++t) {
    threads.emplace_back([&n, t] {
      for (int i = 0; i < kEach; ++i) {
        (void)(i % 2 == 0 ? n.watchdog() : n.status("thread " + std::to_string(t)));
      }
    });
  }
  for (auto &t : threads) {
    t.join();
  }
  EXPECT_EQ(listener_.waitForCount("", kThreads * kEach, kWait).size(), std::size_t{kThreads * kEach});
  EXPECT_EQ(listener_.matching("WATCHDOG=1").size(), std::size_t{kThreads * kEach / 2});
}

TEST(NotifierWatchdog, IntervalFollowsWatchdogUsecAndPid) {
  {
    const ScopedEnv usec("WATCHDOG_USEC", std::nullopt);
    const ScopedEnv pid("WATCHDOG_PID", std::nullopt);
    EXPECT_EQ(Notifier::watchdogInterval(), std::nullopt);
    EXPECT_EQ(Notifier::watchdogPingPeriod(), std::nullopt);
  }
  {
    const ScopedEnv usec("WATCHDOG_USEC", "3000000");
    const ScopedEnv pid("WATCHDOG_PID", std::nullopt);
    EXPECT_EQ(Notifier::watchdogInterval(), std::chrono::microseconds(3'000'000));
    EXPECT_EQ(Notifier::watchdogPingPeriod(), std::chrono::microseconds(1'500'000));
  }
  {
    const ScopedEnv usec("WATCHDOG_USEC", "10000000");
    const ScopedEnv pid("WATCHDOG_PID", std::to_string(::getpid()));
    EXPECT_EQ(Notifier::watchdogInterval(), std::chrono::microseconds(10'000'000));
  }
  {
    // Set by systemd for the main process; a child that inherited it must not ping.
    const ScopedEnv usec("WATCHDOG_USEC", "10000000");
    const ScopedEnv pid("WATCHDOG_PID", std::to_string(::getpid() + 1));
    EXPECT_EQ(Notifier::watchdogInterval(), std::nullopt);
  }
  {
    const ScopedEnv usec("WATCHDOG_USEC", "ten seconds");
    const ScopedEnv pid("WATCHDOG_PID", std::nullopt);
    EXPECT_EQ(Notifier::watchdogInterval(), std::nullopt);
  }
}

} // namespace
} // namespace ici
