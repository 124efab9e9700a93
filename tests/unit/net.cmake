# drivers/net: the socket server skeleton under the control socket and the Modbus server (ctest -R SocketServer).
# Opens Unix sockets in a temp dir and TCP on 127.0.0.1: run inside `unshare --net` (scripts/test.sh does).
ici_add_unit_test(test_socket_server SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_socket_server.cpp
                  LIBS ici_net ici_test_alloc LABELS sanitize-tsan)
