# ici_plc: the Modbus TCP server the PLC talks to (docs/modbus.md) and its config keys.
# modbus_request_handler.cpp is the protocol without a socket (also built alone by tests/fuzz);
# modbus_server.cpp plugs it into the socket server (drivers/net).
# libmodbus is linked privately: only these two files include its headers (STYLE.md habit 1).
# GLOBAL: the tests link the same imported target (a libmodbus client) from another directory.
pkg_check_modules(MODBUS REQUIRED IMPORTED_TARGET GLOBAL libmodbus)

add_library(ici_plc STATIC modbus_request_handler.cpp modbus_server.cpp)
target_include_directories(ici_plc PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(ici_plc PUBLIC ici_config spdlog::spdlog Threads::Threads PRIVATE ici_net PkgConfig::MODBUS
                      icid_warnings)
