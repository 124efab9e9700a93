add_executable(ici-recon main.cpp)
target_link_libraries(ici-recon PRIVATE ici_core ici_io ici_config icid_warnings)
install(TARGETS ici-recon RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
