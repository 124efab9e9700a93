# TGV² throughput against OpenCV's TV-L1 denoiser (Google Benchmark; not part of ctest).
ici_add_bench(bench_tgv ${CMAKE_CURRENT_LIST_DIR}/bench_tgv.cpp LIBS ici_core opencv_photo)
