ici_add_unit_test(test_daemon SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_daemon.cpp LIBS icid_daemon ici_sim)
