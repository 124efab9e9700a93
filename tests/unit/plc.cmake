# drivers/plc: the Modbus TCP server, with mbpoll and a libmodbus client as the PLC (ctest -R Modbus).
# Opens TCP sockets on 127.0.0.1 (and 127.0.0.2 as a second source): run inside `unshare --net`
# (scripts/test.sh does).
ici_add_unit_test(test_modbus_server SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_modbus_server.cpp
                  LIBS ici_plc PkgConfig::MODBUS LABELS plc sanitize-tsan)
