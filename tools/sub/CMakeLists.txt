# ici-sub: subscribes to icid's DDS topics and writes each scan's result directory (docs/dds.md).
add_library(ici_sub_assembler STATIC scan_assembler.cpp)
target_include_directories(ici_sub_assembler PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(ici_sub_assembler PUBLIC ici_io ici_dds_config PRIVATE icid_warnings)
# The per-sample half (checks, source filter, assembly) without the readers: main.cpp and tests/fuzz.
add_library(ici_sub_handler STATIC sample_handler.cpp)
target_link_libraries(ici_sub_handler PUBLIC ici_sub_assembler ici_dds PRIVATE icid_warnings)
add_executable(ici-sub main.cpp)
target_link_libraries(ici-sub PRIVATE ici_sub_handler ici_dds icid_warnings)
install(TARGETS ici-sub RUNTIME DESTINATION bin)
