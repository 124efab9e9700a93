# Test helpers shared by unit and integration tests.
# ici_test_gv_fake: an in-process GigE Vision camera serving given frames (Aravis' GV fake camera).
add_library(ici_test_gv_fake STATIC gv_fake_camera.cpp)
target_include_directories(ici_test_gv_fake PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(ici_test_gv_fake PUBLIC opencv_core PRIVATE PkgConfig::ARAVIS icid_warnings)

# ici_test_process: child processes (e.g. arv-fake-gv-camera-0.8) and waiting for their sockets.
add_library(ici_test_process STATIC child_process.cpp)
target_include_directories(ici_test_process PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(ici_test_process PRIVATE icid_warnings)
