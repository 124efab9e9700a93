# TGV² regulariser (core/tgv.cpp). Compiled from source as well as linked, so the test builds even
# while another part of ici_core is mid-edit.
ici_add_unit_test(test_tgv SOURCES ${PROJECT_SOURCE_DIR}/tests/unit/test_tgv.cpp ${PROJECT_SOURCE_DIR}/core/tgv.cpp
                  LIBS opencv_core opencv_imgproc LABELS tgv)
target_include_directories(test_tgv PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_options(test_tgv PRIVATE -fno-math-errno) # as core/tgv.cpp in ici_core
