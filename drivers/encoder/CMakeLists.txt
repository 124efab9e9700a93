# ici_encoder: the stage position (Modbus TCP client and its simulated twin) and its config keys.
# libmodbus is linked privately: only modbus_encoder.cpp includes its header (STYLE.md habit 1).
pkg_check_modules(MODBUS REQUIRED IMPORTED_TARGET libmodbus)

add_library(ici_encoder STATIC modbus_encoder.cpp sim_encoder.cpp encoder_config.cpp)
target_include_directories(ici_encoder PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(ici_encoder PUBLIC ici_config Threads::Threads PRIVATE PkgConfig::MODBUS icid_warnings)
