# ici-export (PLY, PCD, CSV read back by numpy) and preview.png on an ici-recon result (docs/formats.md).
add_test(NAME export.cloud
         COMMAND ${CMAKE_CURRENT_LIST_DIR}/export_case.sh ${CMAKE_RUNTIME_OUTPUT_DIRECTORY} ${CMAKE_BINARY_DIR}/export)
set_tests_properties(export.cloud PROPERTIES LABELS integration TIMEOUT 120)
