# TGV² throughput against OpenCV's TV-L1 denoiser (Google Benchmark; not part of ctest).
if(NOT TARGET opencv_photo)
  find_package(OpenCV QUIET COMPONENTS photo)
endif()
if(TARGET opencv_photo)
  add_executable(bench_tgv ${PROJECT_SOURCE_DIR}/tests/bench/bench_tgv.cpp)
  target_include_directories(bench_tgv PRIVATE ${PROJECT_SOURCE_DIR})
  target_link_libraries(bench_tgv PRIVATE ici_core opencv_photo benchmark::benchmark icid_warnings)
endif()
