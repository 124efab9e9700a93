# ici-ctl: local control of a running icid through its control socket (docs/control.md).
add_executable(ici-ctl main.cpp)
target_link_libraries(ici-ctl PRIVATE icid_control icid_warnings)
install(TARGETS ici-ctl RUNTIME DESTINATION bin)
