# PairMatcher throughput against OpenCV's StereoBM (Google Benchmark; not part of ctest).
ici_add_bench(bench_matcher ${CMAKE_CURRENT_LIST_DIR}/bench_matcher.cpp LIBS ici_core opencv_calib3d)
