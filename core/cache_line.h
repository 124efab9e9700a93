#pragma once
// The false-sharing granule the concurrency primitives pad to.

#include <cstddef>

namespace ici {

// 64 bytes: the cache line of every x86-64 and ARMv8 core we target. Not
// std::hardware_destructive_interference_size: GCC warns (-Winterference-size) that its value depends
// on -mtune, which would let two translation units disagree on a class layout. (Intel's adjacent-line
// prefetcher fetches lines in pairs, which is why some libraries pad to 128 on x86; not measured here
// yet: bench_ring is the place to try it.)
inline constexpr std::size_t kCacheLineBytes = 64;

} // namespace ici
