// Throughput of ici::SpscRing beside moodycamel::ReaderWriterQueue and boost::lockfree::spsc_queue:
// one producer thread and one consumer thread moving uint32 handles (the payload the pipeline's rings
// carry), pinned to CPUs 0 and 1 when the affinity mask allows, both sides busy-spinning on a full or
// empty queue as pipeline stages under load would. Items per second of the whole transfer.
//   build/bin/bench_ring [--benchmark_filter=...]
//
// `ringCompare/<capacity>` runs the three queues back to back inside each iteration (in rotating order),
// so its ratios (ours / theirs throughput; > 1: ours faster) see the same machine load; the per-queue
// benchmarks give each one's own spread. After the benchmarks, a table of the ringCompare results.
//
// Capacity is the same for all three: SpscRing(capacity) holds exactly that many;
// spsc_queue(capacity) likewise; ReaderWriterQueue(capacity) holds at least that many (its block is
// rounded up to a power of two) and is used with try_enqueue only, which never allocates.

#include "core/spsc_ring.h"

#include <pthread.h>
#include <sched.h>

#include <atomic>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <map>
#include <string>
#include <thread>

#include <benchmark/benchmark.h>
#include <boost/lockfree/spsc_queue.hpp>
#include <readerwriterqueue.h>

namespace {

constexpr uint32_t kItems = 1u << 20; // per transfer

// Pins the calling thread to `cpu`; false when the affinity mask does not allow it.
bool pinTo(int cpu) {
  cpu_set_t set;
  CPU_ZERO(&set);
  CPU_SET(cpu, &set);
  return ::pthread_setaffinity_np(::pthread_self(), sizeof(set), &set) == 0;
}

// Restores the caller's affinity mask when the benchmark is done with it.
class ScopedAffinity {
public:
  ScopedAffinity() { ::pthread_getaffinity_np(::pthread_self(), sizeof(saved_), &saved_); }
  ~ScopedAffinity() { ::pthread_setaffinity_np(::pthread_self(), sizeof(saved_), &saved_); }
  ScopedAffinity(const ScopedAffinity &) = delete;
  ScopedAffinity &operator=(const ScopedAffinity &) = delete;

private:
  cpu_set_t saved_{};
};

// Spinning on a second CPU only makes sense when there is one; otherwise give the other side the CPU.
void relax(bool spin) {
  if (spin) {
#if defined(__x86_64__) || defined(__i386__)
    __builtin_ia32_pause();
#endif
  } else {
    std::this_thread::yield();
  }
}

// The three queues behind one interface: push/pop of a uint32 without allocating.
struct Ours {
  static constexpr const char *kName = "ici::SpscRing";
  explicit Ours(std::size_t capacity) : q(capacity) {}
  bool push(uint32_t v) { return q.tryPush(v); }
  bool pop(uint32_t &v) { return q.tryPop(v); }
  ici::SpscRing<uint32_t> q;
};
struct Moodycamel {
  static constexpr const char *kName = "moodycamel::ReaderWriterQueue";
  explicit Moodycamel(std::size_t capacity) : q(capacity) {}
  bool push(uint32_t v) { return q.try_enqueue(v); }
  bool pop(uint32_t &v) { return q.try_dequeue(v); }
  moodycamel::ReaderWriterQueue<uint32_t> q;
};
struct Boost {
  static constexpr const char *kName = "boost::lockfree::spsc_queue";
  explicit Boost(std::size_t capacity) : q(capacity) {}
  bool push(uint32_t v) { return q.push(v); }
  bool pop(uint32_t &v) { return q.pop(v); }
  boost::lockfree::spsc_queue<uint32_t> q;
};

struct Transfer {
  double seconds = 0.0;
  bool pinned = false;
  bool inOrder = true;
};

// Moves kItems through a fresh queue of `capacity`: producer on this thread (CPU 0), consumer on a
// new one (CPU 1). The clock runs from the consumer being ready to its last item.
template <typename Q>
Transfer transfer(std::size_t capacity) {
  const ScopedAffinity restore;
  const bool spin = std::thread::hardware_concurrency() >= 2;
  Q queue(capacity);
  std::atomic<bool> ready{false};
  std::atomic<bool> consumerPinned{false};
  bool inOrder = true;
  std::thread consumer([&] {
    consumerPinned = pinTo(1);
    ready.store(true, std::memory_order_release);
    uint32_t v = 0;
    for (uint32_t expected = 0; expected < kItems;) {
      if (queue.pop(v)) {
        inOrder = inOrder && v == expected;
        ++expected;
      } else {
        relax(spin);
      }
    }
  });
  const bool producerPinned = pinTo(0);
  while (!ready.load(std::memory_order_acquire)) {
    relax(spin);
  }
  const auto t0 = std::chrono::steady_clock::now();
  for (uint32_t i = 0; i < kItems; ++i) {
    while (!queue.push(i)) {
      relax(spin);
    }
  }
  consumer.join();
  const auto t1 = std::chrono::steady_clock::now();
  return {std::chrono::duration<double>(t1 - t0).count(), producerPinned && consumerPinned, inOrder};
}

template <typename Q>
void ringThroughput(benchmark::State &state) {
  const auto capacity = static_cast<std::size_t>(state.range(0));
  bool pinned = true;
  for (auto _ : state) {
    const Transfer t = transfer<Q>(capacity);
    if (!t.inOrder) {
      state.SkipWithError("items arrived out of order");
      return;
    }
    pinned = pinned && t.pinned;
    state.SetIterationTime(t.seconds);
  }
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations()) * kItems);
  state.SetLabel(std::string(Q::kName) + (pinned ? ", pinned 0/1" : ", unpinned"));
}

struct Comparison {
  double ours = 0.0, moodycamel = 0.0, boost = 0.0; // items/s
  bool pinned = true;
};
std::map<int64_t, Comparison> gComparisons; // capacity → last ringCompare result, for the table

void ringCompare(benchmark::State &state) {
  const auto capacity = static_cast<std::size_t>(state.range(0));
  double ours = 0.0, moody = 0.0, boost = 0.0; // seconds, summed over iterations
  bool pinned = true;
  int round = 0;
  for (auto _ : state) {
    double total = 0.0;
    // Rotate the order so that none of them always runs first (cold caches) or last.
    for (int k = 0; k < 3; ++k) {
      Transfer t;
      switch ((round + k) % 3) {
      case 0:
        t = transfer<Ours>(capacity);
        ours += t.seconds;
        break;
      case 1:
        t = transfer<Moodycamel>(capacity);
        moody += t.seconds;
        break;
      default:
        t = transfer<Boost>(capacity);
        boost += t.seconds;
        break;
      }
      if (!t.inOrder) {
        state.SkipWithError("items arrived out of order");
        return;
      }
      pinned = pinned && t.pinned;
      total += t.seconds;
    }
    ++round;
    state.SetIterationTime(total);
  }
  const double n = static_cast<double>(state.iterations()) * kItems;
  Comparison c{n / ours, n / moody, n / boost, pinned};
  gComparisons[state.range(0)] = c;
  state.counters["ours_Mitems_s"] = c.ours / 1e6;
  state.counters["moodycamel_Mitems_s"] = c.moodycamel / 1e6;
  state.counters["boost_Mitems_s"] = c.boost / 1e6;
  state.counters["ratio_moodycamel"] = c.ours / c.moodycamel;
  state.counters["ratio_boost"] = c.ours / c.boost;
  state.SetLabel(pinned ? "pinned 0/1" : "unpinned");
}

void capacities(benchmark::internal::Benchmark *b) {
  // 16: a pipeline ring of frame handles (full and empty often); 1024: a deep one (rarely either).
  b->Arg(16)->Arg(1024)->UseManualTime()->Unit(benchmark::kMillisecond);
}

BENCHMARK(ringThroughput<Ours>)->Apply(capacities);
BENCHMARK(ringThroughput<Moodycamel>)->Apply(capacities);
BENCHMARK(ringThroughput<Boost>)->Apply(capacities);
BENCHMARK(ringCompare)->Apply(capacities)->Iterations(5);

} // namespace

int main(int argc, char **argv) {
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) {
    return 1;
  }
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  if (!gComparisons.empty()) {
    std::printf("\nringCompare (uint32 handles, %u items per transfer; ratio = ours / theirs, > 1: ours faster)\n",
                kItems);
    std::printf("%8s  %14s  %18s  %14s  %10s  %10s  %s\n", "capacity", "ours Mitems/s", "moodycamel Mitems/s",
                "boost Mitems/s", "vs moody", "vs boost", "threads");
    for (const auto &[capacity, c] : gComparisons) {
      std::printf("%8lld  %14.1f  %18.1f  %14.1f  %10.2f  %10.2f  %s\n", static_cast<long long>(capacity),
                  c.ours / 1e6, c.moodycamel / 1e6, c.boost / 1e6, c.ours / c.moodycamel, c.ours / c.boost,
                  c.pinned ? "pinned 0/1" : "unpinned");
    }
  }
  return 0;
}
