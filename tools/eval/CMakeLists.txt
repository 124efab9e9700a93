# ici_eval: the metrics and the StereoSGBM baseline, as a library so tests call it directly.
add_library(ici_eval STATIC eval.cpp sgbm_baseline.cpp report.cpp)
target_include_directories(ici_eval PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(ici_eval PUBLIC ici_io opencv_calib3d opencv_imgproc PRIVATE icid_warnings)

add_executable(ici-eval main.cpp)
target_link_libraries(ici-eval PRIVATE ici_eval icid_warnings)
install(TARGETS ici-eval RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
