# icid over DDS with real peers in other processes (dds_case.sh): ici-sub's result equals the daemon's,
# late joiners, slow and killed subscribers, wrong-typed and malformed writers, a ROS 2 point-cloud reader. Each case on its own
# DDS domain, so ctest -j cannot cross-talk.
find_package(CycloneDDS REQUIRED)
find_program(ICI_IDLC_TESTS idlc REQUIRED)
set(_dds_gen ${CMAKE_CURRENT_BINARY_DIR}/dds_generated)
add_custom_command(OUTPUT ${_dds_gen}/dds_wrong_tile.c ${_dds_gen}/dds_wrong_tile.h
                   COMMAND ${CMAKE_COMMAND} -E make_directory ${_dds_gen}
                   COMMAND ${ICI_IDLC_TESTS} -o ${_dds_gen} ${CMAKE_CURRENT_LIST_DIR}/dds_wrong_tile.idl
                   DEPENDS ${CMAKE_CURRENT_LIST_DIR}/dds_wrong_tile.idl VERBATIM)
add_executable(dds_wrong_type_peer ${CMAKE_CURRENT_LIST_DIR}/dds_wrong_type_peer.cpp
                                   ${_dds_gen}/dds_wrong_tile.c)
target_include_directories(dds_wrong_type_peer PRIVATE ${_dds_gen})
target_link_libraries(dds_wrong_type_peer PRIVATE ici_dds_config CycloneDDS::ddsc)
add_executable(dds_malformed_peer ${CMAKE_CURRENT_LIST_DIR}/dds_malformed_peer.cpp)
target_link_libraries(dds_malformed_peer PRIVATE ici_dds icid_warnings)
add_executable(dds_ros2_peer ${CMAKE_CURRENT_LIST_DIR}/dds_ros2_peer.cpp)
target_link_libraries(dds_ros2_peer PRIVATE ici_dds icid_warnings)

set(_dds_domain 11)
foreach(_case identical late-joiner slow-killed bad-peers ros2-points)
  # The slow and killed subscribers are rows of docs/reliability.md: in the fault suite.
  if(_case STREQUAL slow-killed)
    set(_name fault.dds-slow-killed)
    set(_labels "fault;integration;dds")
  else()
    set(_name dds.${_case})
    set(_labels "integration;dds")
  endif()
  add_test(NAME ${_name}
           COMMAND ${CMAKE_CURRENT_LIST_DIR}/dds_case.sh ${CMAKE_RUNTIME_OUTPUT_DIRECTORY}
                   ${PROJECT_SOURCE_DIR} ${CMAKE_BINARY_DIR}/dds-tests ${_case} ${_dds_domain})
  set_tests_properties(${_name} PROPERTIES LABELS "${_labels}" TIMEOUT 300)
  math(EXPR _dds_domain "${_dds_domain} + 1")
endforeach()
# The fuzz corpus of fuzz_sub sent over the bus (ici-web's bad-input case, web.cmake).
add_executable(dds_corpus_peer ${CMAKE_CURRENT_LIST_DIR}/dds_corpus_peer.cpp)
target_link_libraries(dds_corpus_peer PRIVATE ici_dds icid_warnings)
