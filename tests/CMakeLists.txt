include(GoogleTest)

add_subdirectory(support)

# ici_add_unit_test(NAME SOURCES... LIBS ...): one gtest executable, discovered into ctest with label "unit".
function(ici_add_unit_test name)
  cmake_parse_arguments(T "" "" "SOURCES;LIBS;LABELS" ${ARGN})
  add_executable(${name} ${T_SOURCES})
  target_link_libraries(${name} PRIVATE ${T_LIBS} GTest::gtest GTest::gtest_main GTest::gmock icid_warnings)
  target_compile_definitions(${name} PRIVATE ICI_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
                                             ICI_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}")
  set(_labels unit ${T_LABELS})
  gtest_discover_tests(${name} PROPERTIES LABELS "${_labels}" DISCOVERY_TIMEOUT 120)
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
