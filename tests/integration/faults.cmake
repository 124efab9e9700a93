# Fault injection against the running icid (docs/reliability.md; scripts/reliability.sh collects the
# RELIABILITY lines the cases print). The disk cases mount tmpfs in a private mount namespace: root only (skipped otherwise).
set(_f_dir ${CMAKE_CURRENT_LIST_DIR})
# The camera cases use arv-fake-gv-camera-0.8, whose GVCP port is fixed (RESOURCE_LOCK gvcamera). The DDS
# subscriber case (fault.dds-slow-killed) is registered in dds.cmake.
set(_f_camera camera-restart camera-lost-idle camera-silent camera-loss-1 camera-loss-5 camera-loss-20
               camera-lossy-link)
foreach(_case plc-flood plc-misbehave plc-start-storm disk-output disk-record sigkill ${_f_camera}
              camera-counter-jump encoder-stopped encoder-frozen encoder-backwards)
  add_test(NAME fault.${_case}
           COMMAND ${_f_dir}/faults_case.sh ${CMAKE_RUNTIME_OUTPUT_DIRECTORY} ${PROJECT_SOURCE_DIR}
                   ${CMAKE_BINARY_DIR}/fault-tests ${_case})
  set_tests_properties(fault.${_case} PROPERTIES LABELS "fault;integration" TIMEOUT 120
                       SKIP_RETURN_CODE 77) # the disk cases without root
  if(_case IN_LIST _f_camera)
    set_tests_properties(fault.${_case} PROPERTIES RESOURCE_LOCK gvcamera)
  endif()
endforeach()
