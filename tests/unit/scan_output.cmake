ici_add_unit_test(test_scan_output SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_scan_output.cpp LIBS icid_daemon)
