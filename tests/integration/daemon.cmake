# The icid binary end to end with real peers (ici-ctl, a NOTIFY_SOCKET listener, the Aravis fake camera).
set(_d_dir ${CMAKE_CURRENT_LIST_DIR})
# (The fake camera killed and restarted, and packet loss, are fault cases: faults.cmake.)
foreach(_case check once ctl notify modbus recipes)
  add_test(NAME daemon.${_case}
           COMMAND ${_d_dir}/daemon_case.sh ${CMAKE_RUNTIME_OUTPUT_DIRECTORY} ${PROJECT_SOURCE_DIR}
                   ${CMAKE_BINARY_DIR}/daemon-tests ${_case})
  set_tests_properties(daemon.${_case} PROPERTIES LABELS "integration;daemon" TIMEOUT 300)
endforeach()
