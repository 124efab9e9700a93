# bench_dds_publish: synthetic daemon-sized tiles through DdsPublisher (scripts/bench_dds.sh), outside ctest.
add_executable(bench_dds_publish ${CMAKE_CURRENT_LIST_DIR}/bench_dds_publish.cpp)
target_link_libraries(bench_dds_publish PRIVATE ici_dds icid_warnings)
