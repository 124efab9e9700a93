# ici-optics: the optics calculator of DESIGN §4 (docs/optics.md). The library carries the equations so
# the tests and other tools use the same numbers as the command line.
add_library(ici_optics STATIC optics_calc.cpp)
target_include_directories(ici_optics PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(ici_optics PRIVATE icid_warnings)

add_executable(ici-optics main.cpp)
target_link_libraries(ici-optics PRIVATE ici_optics icid_warnings)
install(TARGETS ici-optics RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
