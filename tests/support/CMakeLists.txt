# Helpers shared by tests (not installed, not linked into any product binary).

# ici_test_alloc: replaces the global operator new/delete to count allocations (alloc_counter.h).
# Link it only into test executables that read the counts: it changes the allocator of the whole binary.
add_library(ici_test_alloc STATIC alloc_counter.cpp)
target_include_directories(ici_test_alloc PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(ici_test_alloc PRIVATE icid_warnings)

# ici_test_notify: a fake systemd notification socket (notify_listener.h).
add_library(ici_test_notify STATIC notify_listener.cpp)
target_include_directories(ici_test_notify PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(ici_test_notify PUBLIC Threads::Threads PRIVATE icid_warnings)

# ici_test_gv_fake: an in-process GigE Vision camera serving given frames (Aravis' GV fake camera).
add_library(ici_test_gv_fake STATIC gv_fake_camera.cpp)
target_include_directories(ici_test_gv_fake PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(ici_test_gv_fake PUBLIC opencv_core PRIVATE PkgConfig::ARAVIS icid_warnings)

# ici_test_process: child processes (e.g. arv-fake-gv-camera-0.8) and waiting for their sockets.
add_library(ici_test_process STATIC child_process.cpp)
target_include_directories(ici_test_process PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(ici_test_process PRIVATE icid_warnings)
