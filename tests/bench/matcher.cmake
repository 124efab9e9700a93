# PairMatcher integer-search throughput against OpenCV's StereoBM (Google Benchmark; not part of ctest).
if(NOT TARGET opencv_calib3d)
  find_package(OpenCV QUIET COMPONENTS calib3d)
endif()
if(TARGET opencv_calib3d)
  add_executable(bench_matcher ${PROJECT_SOURCE_DIR}/tests/bench/bench_matcher.cpp)
  target_include_directories(bench_matcher PRIVATE ${PROJECT_SOURCE_DIR})
  target_link_libraries(bench_matcher PRIVATE ici_core opencv_calib3d benchmark::benchmark icid_warnings)
endif()
