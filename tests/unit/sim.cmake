# ici-sim: renderer physics, schedule, sensor model, presets and scan output.
ici_add_unit_test(test_sim SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_sim.cpp LIBS ici_sim ici_io opencv_imgproc)
