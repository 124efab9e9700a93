# core/io (scan and result formats) and the ici-eval metrics.
ici_add_unit_test(test_scan_io SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/unit/test_scan_io.cpp LIBS ici_io)
ici_add_unit_test(test_result_io SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/unit/test_result_io.cpp LIBS ici_io)
if(TARGET ici_eval)
  ici_add_unit_test(test_eval SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/unit/test_eval.cpp LIBS ici_eval ici_io)
  add_dependencies(test_eval ici-eval) # the test also runs the executable
endif()
# preview.png and point clouds of a result (core/io/preview, core/io/cloud_export).
ici_add_unit_test(test_preview SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/unit/test_preview.cpp LIBS ici_io)
ici_add_unit_test(test_cloud_export SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/unit/test_cloud_export.cpp LIBS ici_io)
ici_add_unit_test(test_file_batch SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/unit/test_file_batch.cpp LIBS ici_io)
