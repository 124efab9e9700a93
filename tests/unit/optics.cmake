# ici-optics calculator (tools/optics).
ici_add_unit_test(test_optics SOURCES ${PROJECT_SOURCE_DIR}/tests/unit/test_optics.cpp LIBS ici_optics LABELS optics)
add_dependencies(test_optics ici-optics) # one test runs the executable
