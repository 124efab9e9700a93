# ici_camera: the Camera backends (aravis, sim, replay), their config keys and the factory.
# Aravis is linked privately: only aravis_camera.cpp includes its headers (STYLE.md habit 1).
# GLOBAL: the test support library links the same imported target from another directory.
pkg_check_modules(ARAVIS REQUIRED IMPORTED_TARGET GLOBAL aravis-0.8)

add_library(ici_camera STATIC camera.cpp aravis_camera.cpp sim_camera.cpp replay_camera.cpp camera_config.cpp camera_factory.cpp)
target_include_directories(ici_camera PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(ici_camera PUBLIC ici_core ici_io ici_sim ici_config ici_encoder opencv_imgcodecs spdlog::spdlog
                                 Threads::Threads
                                 PRIVATE PkgConfig::ARAVIS icid_warnings)
