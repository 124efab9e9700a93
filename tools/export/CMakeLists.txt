add_executable(ici-export main.cpp)
target_link_libraries(ici-export PRIVATE ici_io icid_warnings)
install(TARGETS ici-export RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
