# ici-sub's per-sample handler fed with samples decoded by Cyclone's deserializer (drivers/dds/
# cdr_sample.h), as the fuzz target fuzz_sub does; no sockets, no participant. And the tool that writes
# fuzz_sub's seed corpus (tests/fuzz/corpus/sub/, docs/fuzzing.md).
ici_add_unit_test(test_sub_samples SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_sub_samples.cpp
                  LIBS ici_sub_handler LABELS dds)
add_executable(make_sub_corpus ${PROJECT_SOURCE_DIR}/tests/fuzz/make_sub_corpus.cpp)
target_link_libraries(make_sub_corpus PRIVATE ici_dds icid_warnings)
