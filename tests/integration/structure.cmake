# The source layout rules of docs/architecture.md (issue 25's checks).
add_test(NAME structure.layout COMMAND ${CMAKE_CURRENT_LIST_DIR}/structure_case.sh ${PROJECT_SOURCE_DIR})
set_tests_properties(structure.layout PROPERTIES LABELS "integration")
