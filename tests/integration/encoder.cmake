# icid with transport.source encoder against the pymodbus stage controller (tests/support/stage_server.py)
# on 127.0.0.1:15620 (one stage at a time: RESOURCE_LOCK), the sim camera riding the same stage.
set(_e_dir ${CMAKE_CURRENT_LIST_DIR})
# (The stage controller stopped mid-scan is a fault case: faults.cmake, fault.encoder-stopped.)
foreach(_case constant varying wrong-scale reversed)
  add_test(NAME encoder.${_case}
           COMMAND ${_e_dir}/encoder_case.sh ${CMAKE_RUNTIME_OUTPUT_DIRECTORY} ${PROJECT_SOURCE_DIR}
                   ${CMAKE_BINARY_DIR}/encoder-tests ${_case})
  set_tests_properties(encoder.${_case} PROPERTIES LABELS "integration;encoder;modbus" TIMEOUT 300
                       RESOURCE_LOCK stage_server)
endforeach()
