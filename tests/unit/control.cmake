# daemon/control: the control socket server, its client and its JSON helper (ctest -R Control).
ici_add_unit_test(test_control_server SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_control_server.cpp
                  LIBS icid_control LABELS sanitize-tsan)
ici_add_unit_test(test_control_json SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_control_json.cpp LIBS icid_control)
