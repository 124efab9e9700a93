# ici_strobe: the light sequence drivers (gpiod light-select lines and the simulated twin), the shared
# strobe sequence, config keys and the camera-line settings. libgpiod (v1 API) is linked privately: only
# gpiod_strobe.cpp includes its header (STYLE.md habit 1).
pkg_check_modules(GPIOD REQUIRED IMPORTED_TARGET libgpiod)

add_library(ici_strobe STATIC strobe.cpp sim_strobe.cpp gpiod_strobe.cpp strobe_config.cpp strobe_factory.cpp)
target_include_directories(ici_strobe PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(ici_strobe PUBLIC ici_core ici_config PRIVATE PkgConfig::GPIOD icid_warnings)
