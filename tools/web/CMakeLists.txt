# ici-web: a live, read-only web view fed over DDS (docs/web.md). The page (page.html) is compiled in.
find_package(PkgConfig REQUIRED)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
file(READ ${CMAKE_CURRENT_SOURCE_DIR}/page.html ICI_WEB_PAGE_HTML)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/page.html)
configure_file(page_html.h.in ${CMAKE_CURRENT_BINARY_DIR}/include/tools/web/page_html.h @ONLY)

# The state and the HTTP side without main(): ici-web and its tests.
add_library(ici_web STATIC live_view.cpp metrics.cpp scan_files.cpp web_config.cpp web_server.cpp)
target_include_directories(ici_web PUBLIC ${PROJECT_SOURCE_DIR} PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/include)
target_link_libraries(ici_web PUBLIC ici_sub_handler ici_config PkgConfig::HTTPLIB PRIVATE icid_warnings)
add_executable(ici-web main.cpp)
target_link_libraries(ici-web PRIVATE ici_web ici_dds icid_warnings)
install(TARGETS ici-web RUNTIME DESTINATION bin)
