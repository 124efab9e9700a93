include(GNUInstallDirs)

# icid_notify: sd_notify and the structured journal entries (notify.h, journal.h); the only place
# libsystemd is linked.
pkg_check_modules(SYSTEMD REQUIRED IMPORTED_TARGET libsystemd)
add_library(icid_notify STATIC notify.cpp journal.cpp)
target_include_directories(icid_notify PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(icid_notify PRIVATE PkgConfig::SYSTEMD icid_warnings)

add_subdirectory(control)

# config/icid.yaml is compiled in as the default config.
file(READ ${PROJECT_SOURCE_DIR}/config/icid.yaml ICID_EMBEDDED_CONFIG)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/config/icid.yaml)
configure_file(embedded_config.h.in ${CMAKE_CURRENT_BINARY_DIR}/generated/daemon/embedded_config.h @ONLY)

# icid_daemon: the composition root (config → drivers → pipeline) and the scan lifecycle.
add_library(icid_daemon STATIC daemon.cpp daemon_config.cpp devices.cpp encoder_placement.cpp pipeline.cpp
                               scan_output.cpp stage.cpp strobe_driver.cpp thread_plan.cpp
                               stages/acquisition.cpp stages/demux.cpp stages/matcher.cpp stages/integrate.cpp
                               stages/tgv.cpp stages/output.cpp stages/recorder.cpp stages/publish.cpp)
target_include_directories(icid_daemon PUBLIC ${PROJECT_SOURCE_DIR} ${CMAKE_CURRENT_BINARY_DIR}/generated)
target_link_libraries(icid_daemon PUBLIC ici_core ici_io ici_config ici_camera ici_plc ici_encoder ici_strobe ici_dds
                                  icid_control Threads::Threads
                                  PRIVATE icid_notify icid_warnings)

add_executable(icid main.cpp)
target_link_libraries(icid PRIVATE icid_daemon icid_notify icid_warnings)
install(TARGETS icid RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
