# ici-web without sockets: its config, its LiveView fed through ici-sub's per-sample handler, the live
# stream's events, the recent scans on disk, the Prometheus text (tools/web/, docs/web.md).
ici_add_unit_test(test_web SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_web.cpp LIBS ici_web LABELS web)
