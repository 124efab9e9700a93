# drivers/camera: the sim, replay and aravis backends and their config keys.
ici_add_unit_test(test_camera_sim SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_camera_sim.cpp
                  LIBS ici_camera ici_sim LABELS camera sanitize-tsan)
ici_add_unit_test(test_camera_replay SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_camera_replay.cpp
                  LIBS ici_camera ici_sim LABELS camera)
ici_add_unit_test(test_camera_config SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_camera_config.cpp
                  LIBS ici_camera LABELS camera)
# GigE Vision on 127.0.0.1:3956 (in-process fake, and the arv-fake-gv-camera-0.8 process): one at a
# time, inside the network namespace that scripts/test.sh runs ctest in.
ici_add_unit_test(test_camera_aravis SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_camera_aravis.cpp
                  LIBS ici_camera ici_test_gv_fake PkgConfig::ARAVIS LABELS camera aravis sanitize-tsan
                  PROPERTIES RESOURCE_LOCK gvcamera)
ici_add_unit_test(test_camera_aravis_process SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_camera_aravis_process.cpp
                  LIBS ici_camera ici_test_process LABELS camera aravis PROPERTIES RESOURCE_LOCK gvcamera)
