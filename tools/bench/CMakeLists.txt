# bench_modbus: Modbus TCP round-trip latency against a running icid (scripts/bench-modbus.sh). A plain
# executable, not a Google Benchmark target, so it is part of the default build whether or not Google
# Benchmark is installed. Not installed: it is a development tool.
add_executable(bench_modbus bench_modbus.cpp)
target_link_libraries(bench_modbus PRIVATE PkgConfig::MODBUS icid_warnings)
