include(GoogleTest)

add_subdirectory(support) # helpers shared by unit and integration tests (tests/support)

# The tests ThreadSanitizer runs (label sanitize-tsan; the tsan test preset, scripts/sanitize.sh tsan,
# docs/sanitizers.md): this target builds exactly what they need, so the tsan build skips the rest.
add_custom_target(ici_sanitize_tsan)

# ici_add_unit_test(NAME SOURCES... LIBS ... [LABELS ...] [PROPERTIES prop value ...]): one gtest executable,
# discovered into ctest with label "unit"; PROPERTIES go to every discovered test (e.g. RESOURCE_LOCK).
# LABELS sanitize-tsan also makes ici_sanitize_tsan build it.
function(ici_add_unit_test name)
  cmake_parse_arguments(T "" "" "SOURCES;LIBS;LABELS;PROPERTIES" ${ARGN})
  add_executable(${name} ${T_SOURCES})
  target_link_libraries(${name} PRIVATE ${T_LIBS} GTest::gtest GTest::gtest_main GTest::gmock icid_warnings)
  target_compile_definitions(${name} PRIVATE ICI_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
                                             ICI_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 120)
  if("sanitize-tsan" IN_LIST T_LABELS)
    add_dependencies(ici_sanitize_tsan ${name})
  endif()
  # Labels and properties are set at ctest time on the discovered test list (${name}_TESTS):
  # gtest_discover_tests' own PROPERTIES flattens list values, so a second label would become a
  # property name.
  set(_labels unit ${T_LABELS})
  set(_set "set_tests_properties(\${${name}_TESTS} PROPERTIES LABELS [==[${_labels}]==]")
  list(LENGTH T_PROPERTIES _n)
  if(_n GREATER 0)
    math(EXPR _last "${_n} - 1")
    foreach(_i RANGE 0 ${_last} 2)
      math(EXPR _j "${_i} + 1")
      list(GET T_PROPERTIES ${_i} _prop)
      list(GET T_PROPERTIES ${_j} _value)
      string(APPEND _set " ${_prop} [==[${_value}]==]")
    endforeach()
  endif()
  file(WRITE ${CMAKE_CURRENT_BINARY_DIR}/${name}_properties.cmake "if(DEFINED ${name}_TESTS)\n  ${_set})\nendif()\n")
  set_property(DIRECTORY APPEND PROPERTY TEST_INCLUDE_FILES ${CMAKE_CURRENT_BINARY_DIR}/${name}_properties.cmake)
endfunction()

# Each module registers its tests in its own fragment (tests/unit/<module>.cmake,
# tests/integration/<topic>.cmake, tests/bench/<topic>.cmake) so modules stay independent.
file(GLOB ICI_UNIT_FRAGMENTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/unit/*.cmake)
foreach(_f IN LISTS ICI_UNIT_FRAGMENTS)
  include(${_f})
endforeach()

file(GLOB ICI_INTEGRATION_FRAGMENTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/integration/*.cmake)
foreach(_f IN LISTS ICI_INTEGRATION_FRAGMENTS)
  include(${_f})
endforeach()

# ici_add_bench(NAME SOURCE LIBS ...): a Google Benchmark executable, outside ctest (scripts/bench.sh).
function(ici_add_bench name source)
  cmake_parse_arguments(B "" "" "LIBS" ${ARGN})
  add_executable(${name} ${source})
  target_link_libraries(${name} PRIVATE ${B_LIBS} benchmark::benchmark icid_warnings)
endfunction()

if(ICID_BUILD_BENCH)
  find_package(benchmark QUIET)
  if(benchmark_FOUND)
    file(GLOB ICI_BENCH_FRAGMENTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench/*.cmake)
    foreach(_f IN LISTS ICI_BENCH_FRAGMENTS)
      include(${_f})
    endforeach()
  endif()
endif()

# Integration cases that also run under the asan preset (CMakePresets.json; docs/sanitizers.md says why
# these): each binary's main paths with its real peers and the error paths of bad input. (The fault
# cases wait for scans with fixed time-outs that the sanitized daemon does not meet.)
set_property(TEST daemon.check daemon.once daemon.ctl daemon.modbus control.ici_ctl recon.cli.telecentric
                  recon.cli.bad-light recon.cli.bad-config dds.identical dds.bad-peers
             APPEND PROPERTY LABELS sanitize-asan)
