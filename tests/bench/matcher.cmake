# PairMatcher throughput against OpenCV's StereoBM (Google Benchmark; not part of ctest).
ici_add_bench(bench_matcher ${CMAKE_CURRENT_LIST_DIR}/bench_matcher.cpp LIBS ici_core opencv_calib3d)
# The whole pipeline's OpenCV peer: read a scan's frames and run two StereoBM calls per frame (no
# Google Benchmark: one pass over a scan, timed as a whole).
add_executable(bench_stereobm_scan ${CMAKE_CURRENT_LIST_DIR}/bench_stereobm_scan.cpp)
target_link_libraries(bench_stereobm_scan PRIVATE ici_io opencv_calib3d opencv_imgcodecs icid_warnings)
