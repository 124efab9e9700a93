# drivers/dds and ici-sub's assembler: sample checks, the loopback XML, the publisher against an
# in-process reader, the ROS 2 Image layout. Opens DDS sockets on loopback: one domain of its own (40),
# RESOURCE_LOCK so its cases never overlap.
ici_add_unit_test(test_dds SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_dds.cpp
                  LIBS ici_dds ici_sub_assembler LABELS dds sanitize-tsan PROPERTIES RESOURCE_LOCK dds_unit)
# The daemon's publish stage against the Publisher twin (no sockets).
ici_add_unit_test(test_daemon_publish SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_daemon_publish.cpp
                  LIBS icid_daemon ici_sim LABELS dds sanitize-tsan)
