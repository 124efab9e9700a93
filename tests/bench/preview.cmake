# What preview.png costs the output stage per tile and per result (Google Benchmark; not part of ctest).
ici_add_bench(bench_preview ${CMAKE_CURRENT_LIST_DIR}/bench_preview.cpp LIBS ici_io)
