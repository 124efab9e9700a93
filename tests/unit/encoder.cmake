# drivers/encoder: sample ring, unwrapping, config, sim twin, and the Modbus client against the pymodbus
# stage (tests/support/stage_server.py, Debian's /usr/bin/python3) on 127.0.0.1:15021-15028 inside the
# network namespace scripts/test.sh runs ctest in.
ici_add_unit_test(test_encoder SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_encoder.cpp
                  LIBS ici_encoder ici_camera ici_sim ici_test_process LABELS encoder modbus sanitize-tsan)
