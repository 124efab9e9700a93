ici_add_unit_test(test_daemon SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_daemon.cpp
                  LIBS icid_daemon ici_sim LABELS sanitize-tsan)
ici_add_unit_test(test_daemon_gv SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_daemon_gv.cpp
                  LIBS icid_daemon ici_sim ici_test_gv_fake LABELS camera aravis sanitize-tsan
                  PROPERTIES RESOURCE_LOCK gvcamera)
ici_add_unit_test(test_daemon_config SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_daemon_config.cpp LIBS icid_daemon)
ici_add_unit_test(test_daemon_line SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_daemon_line.cpp
                  LIBS icid_daemon ici_sim LABELS strobe encoder sanitize-tsan)
ici_add_unit_test(test_stage SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_stage.cpp LIBS icid_daemon LABELS sanitize-tsan)
ici_add_unit_test(test_encoder_placement SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_encoder_placement.cpp
                  LIBS icid_daemon LABELS encoder sanitize-tsan)
ici_add_unit_test(test_devices SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_devices.cpp LIBS icid_daemon)
