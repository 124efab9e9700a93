# SpscRing throughput beside moodycamel::ReaderWriterQueue and boost::lockfree::spsc_queue (Google
# Benchmark; not part of ctest). Both are header-only and live in /usr/include (libreaderwriterqueue-dev,
# libboost-dev). ici_core only for the include path: the ring is header-only.
ici_add_bench(bench_ring ${CMAKE_CURRENT_LIST_DIR}/bench_ring.cpp LIBS ici_core Threads::Threads)
