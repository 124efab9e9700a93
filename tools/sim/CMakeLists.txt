# ici-sim: the command-line simulator over the simulator library (sim/, ici_sim).
add_executable(ici-sim main.cpp)
target_link_libraries(ici-sim PRIVATE ici_sim icid_warnings)
install(TARGETS ici-sim RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
