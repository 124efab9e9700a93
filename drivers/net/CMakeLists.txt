# ici_net: the one poll loop under the daemon's socket servers (socket_server.h): the control socket
# (daemon/control) and the Modbus TCP server (drivers/plc) plug their protocols into it.
# Standard library, spdlog and POSIX sockets only.
add_library(ici_net STATIC socket_server.cpp)
target_include_directories(ici_net PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(ici_net PUBLIC spdlog::spdlog Threads::Threads PRIVATE icid_warnings)
