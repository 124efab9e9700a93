ici_add_unit_test(test_geometry SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_geometry.cpp LIBS ici_core)
ici_add_unit_test(test_light_sequence SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_light_sequence.cpp LIBS ici_core)
ici_add_unit_test(test_matcher SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_matcher.cpp LIBS ici_core)
ici_add_unit_test(test_photometric SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_photometric.cpp LIBS ici_core)
ici_add_unit_test(test_normal_guide SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_normal_guide.cpp LIBS ici_core)
ici_add_unit_test(test_config SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_config.cpp LIBS ici_config)
ici_add_unit_test(test_reconstructor SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_reconstructor.cpp LIBS ici_core ici_sim)
ici_add_unit_test(test_steady_state SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_steady_state.cpp
                  LIBS ici_core ici_sim ici_test_alloc LABELS sanitize-tsan)
ici_add_unit_test(test_box_filter SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_box_filter.cpp LIBS ici_core)
ici_add_unit_test(test_verdict SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_verdict.cpp LIBS ici_core)
ici_add_unit_test(test_light_stack SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_light_stack.cpp LIBS ici_core ici_sim
                  LABELS sanitize-tsan)
ici_add_unit_test(test_integrator SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_integrator.cpp LIBS ici_core)
ici_add_unit_test(test_tile_finisher SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_tile_finisher.cpp LIBS ici_core ici_sim
                  LABELS sanitize-tsan)
ici_add_unit_test(test_motion_check SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_motion_check.cpp LIBS ici_core ici_sim)
ici_add_unit_test(test_root_search SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_root_search.cpp
                  LIBS ici_core ici_sim ici_optics)
ici_add_unit_test(test_huge_pages SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_huge_pages.cpp LIBS ici_core)
