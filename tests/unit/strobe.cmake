# drivers/strobe: sim pulses over a gapped scan, gpiod refusing without a chip, config, camera lines.
ici_add_unit_test(test_strobe SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_strobe.cpp
                  LIBS ici_strobe LABELS strobe sanitize-tsan)
