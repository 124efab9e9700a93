#pragma once
// The false-sharing granule the concurrency primitives pad to.

#include <cstddef>

namespace ici {

// 64 bytes: the cache line of every x86-64 and ARMv8 core we target. Not
// std::hardware_destructive_interference_size: GCC warns (-Winterference-size) that its value depends
// on -mtune, which would let two translation units disagree on a class layout. Intel's adjacent-line
// prefetcher can still pull a neighbouring line in pairs; bench_ring measured no gain from 128 for our
// two-index rings, so the smaller, documented value stays.
inline constexpr std::size_t kCacheLineBytes = 64;

} // namespace ici
