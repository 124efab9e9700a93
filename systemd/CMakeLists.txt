# The systemd unit and its companions (DESIGN §6). Paths follow GNUInstallDirs, so a package built
# with -DCMAKE_INSTALL_PREFIX=/usr gets /usr/bin/icid and /etc/icid/icid.yaml in the unit.
include(GNUInstallDirs)

# icid.service is a template: the configured copy in the build tree is what is installed and verified.
configure_file(icid.service ${CMAKE_CURRENT_BINARY_DIR}/icid.service @ONLY)

install(FILES ${CMAKE_CURRENT_BINARY_DIR}/icid.service DESTINATION lib/systemd/system COMPONENT systemd)
# ici-web, the read-only web view (docs/web.md), and its config.
configure_file(ici-web.service ${CMAKE_CURRENT_BINARY_DIR}/ici-web.service @ONLY)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/ici-web.service DESTINATION lib/systemd/system COMPONENT systemd)
install(FILES ${PROJECT_SOURCE_DIR}/config/ici-web.yaml DESTINATION ${CMAKE_INSTALL_FULL_SYSCONFDIR}/icid
        COMPONENT systemd)
install(FILES icid.sysusers DESTINATION lib/sysusers.d RENAME icid.conf COMPONENT systemd)
# The shipped default config. FULL_SYSCONFDIR because that is the path the unit names: GNUInstallDirs
# maps prefix /usr to /etc there, while the relative SYSCONFDIR would give /usr/etc. OPTIONAL until
# config/icid.yaml exists.
install(FILES ${PROJECT_SOURCE_DIR}/config/icid.yaml DESTINATION ${CMAKE_INSTALL_FULL_SYSCONFDIR}/icid
        COMPONENT systemd OPTIONAL)
