# sd_notify wrapper (daemon/notify.h) against a fake notification socket (tests/support/notify_listener.h).
ici_add_unit_test(test_notify SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_notify.cpp
                  LIBS icid_notify ici_test_notify LABELS sanitize-tsan)
