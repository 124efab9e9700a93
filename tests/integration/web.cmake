# ici-web against a real daemon on DDS (web_case.sh): headless Chromium loads the page during a scan and
# what it shows is checked against ici-ctl status and the daemon's result; ici-web lives through the fuzz
# corpus on the bus, too many and stalled browsers and a daemon that dies and comes back. Each case on
# its own DDS domain and HTTP port (the port + 1 is Chromium's DevTools port).
set(_web_domain 25)
set(_web_port 18620) # 7400 + 250·44 + 220: outside every DDS domain's ports
foreach(_case browser bad-input)
  add_test(NAME web.${_case}
           COMMAND ${CMAKE_CURRENT_LIST_DIR}/web_case.sh ${CMAKE_RUNTIME_OUTPUT_DIRECTORY} ${PROJECT_SOURCE_DIR}
                   ${CMAKE_BINARY_DIR}/web-tests ${_case} ${_web_domain} ${_web_port})
  set_tests_properties(web.${_case} PROPERTIES LABELS "integration;dds;web" TIMEOUT 300)
  math(EXPR _web_domain "${_web_domain} + 1")
  math(EXPR _web_port "${_web_port} + 10")
endforeach()
