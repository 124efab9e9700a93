# The installed systemd unit and sysusers file (systemd/): verify prints nothing, sysusers accepts the
# user, and the unit's exposure score (systemd-analyze security) stays at or below 2.5 ("OK").
include(GNUInstallDirs)
add_test(NAME systemd.unit
         COMMAND ${CMAKE_CURRENT_LIST_DIR}/systemd_case.sh ${CMAKE_BINARY_DIR} ${CMAKE_RUNTIME_OUTPUT_DIRECTORY}
                 ${CMAKE_BINARY_DIR}/systemd-test ${CMAKE_INSTALL_PREFIX} ${CMAKE_INSTALL_FULL_BINDIR}
                 ${CMAKE_INSTALL_FULL_SYSCONFDIR} 25)
set_tests_properties(systemd.unit PROPERTIES LABELS integration TIMEOUT 60 SKIP_RETURN_CODE 77)

# The scan and fault log lines as structured journal entries, received by a journald stand-in speaking
# the native protocol on /run/systemd/journal/socket (a private mount namespace: root only).
add_test(NAME systemd.journal-fields
         COMMAND ${CMAKE_CURRENT_LIST_DIR}/journal_case.sh ${CMAKE_RUNTIME_OUTPUT_DIRECTORY} ${PROJECT_SOURCE_DIR}
                 ${CMAKE_BINARY_DIR}/journal-test)
set_tests_properties(systemd.journal-fields PROPERTIES LABELS integration TIMEOUT 120 SKIP_RETURN_CODE 77)
