# ici-ctl against a ControlServer hosted by a toy daemon (ctl_fake_icid): exit codes, printed JSON,
# socket life cycle. ctl_case.sh has the cases.
add_executable(ctl_fake_icid ${CMAKE_CURRENT_LIST_DIR}/ctl_fake_icid.cpp)
target_link_libraries(ctl_fake_icid PRIVATE icid_control icid_warnings)
add_test(NAME control.ici_ctl COMMAND ${CMAKE_CURRENT_LIST_DIR}/ctl_case.sh ${CMAKE_RUNTIME_OUTPUT_DIRECTORY}
                                ${CMAKE_BINARY_DIR}/ctl-work)
set_tests_properties(control.ici_ctl PROPERTIES LABELS "integration;control" TIMEOUT 60)
