# icid_control: the daemon's local control socket (server, its protocol) and the client ici-ctl uses.
# Standard library, spdlog and POSIX sockets only; the server's poll loop is ici_net's (drivers/net).
add_library(icid_control STATIC control_server.cpp control_client.cpp)
target_include_directories(icid_control PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(icid_control PUBLIC Threads::Threads spdlog::spdlog PRIVATE ici_net icid_warnings)
