# The installed systemd unit and sysusers file (systemd/): verify prints nothing, sysusers accepts the
# user, and the unit's exposure score (systemd-analyze security) stays at or below 2.5 ("OK").
include(GNUInstallDirs)
add_test(NAME systemd.unit
         COMMAND ${CMAKE_CURRENT_LIST_DIR}/systemd_case.sh ${CMAKE_BINARY_DIR} ${CMAKE_RUNTIME_OUTPUT_DIRECTORY}
                 ${CMAKE_BINARY_DIR}/systemd-test ${CMAKE_INSTALL_PREFIX} ${CMAKE_INSTALL_FULL_BINDIR}
                 ${CMAKE_INSTALL_FULL_SYSCONFDIR} 25)
set_tests_properties(systemd.unit PROPERTIES LABELS integration TIMEOUT 60 SKIP_RETURN_CODE 77)
