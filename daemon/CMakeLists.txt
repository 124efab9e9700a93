# icid_notify: sd_notify for the daemon (notify.h); the only place libsystemd is linked.
pkg_check_modules(SYSTEMD REQUIRED IMPORTED_TARGET libsystemd)
add_library(icid_notify STATIC notify.cpp)
target_include_directories(icid_notify PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(icid_notify PRIVATE PkgConfig::SYSTEMD icid_warnings)
