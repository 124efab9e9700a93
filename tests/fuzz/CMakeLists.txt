# libFuzzer targets (docs/fuzzing.md), built only by the fuzz preset (clang, -DICI_FUZZ=ON, build-fuzz/),
# which configures nothing else of the tree. Each target compiles the sources it reaches itself, with
# coverage instrumentation, AddressSanitizer and UndefinedBehaviorSanitizer (any UB report is a crash);
# the system libraries under them (yaml-cpp, OpenCV, libmodbus) are used as installed, uninstrumented.
if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  message(FATAL_ERROR "ICI_FUZZ needs clang's libFuzzer: cmake --preset fuzz")
endif()

add_library(ici_fuzz_flags INTERFACE)
# -O1 and line tables only: the CI run builds all of this first (scripts/fuzz.sh), so compile time counts.
target_compile_options(ici_fuzz_flags INTERFACE -O1 -gline-tables-only -fsanitize=fuzzer-no-link,address,undefined
                       -fno-sanitize-recover=all -fno-omit-frame-pointer)
target_link_options(ici_fuzz_flags INTERFACE -fsanitize=fuzzer,address,undefined)
target_include_directories(ici_fuzz_flags INTERFACE ${PROJECT_SOURCE_DIR})

pkg_check_modules(MODBUS REQUIRED IMPORTED_TARGET libmodbus)

# config/icid.yaml compiled in, as daemon/CMakeLists.txt does for icid.
file(READ ${PROJECT_SOURCE_DIR}/config/icid.yaml ICID_EMBEDDED_CONFIG)
configure_file(${PROJECT_SOURCE_DIR}/daemon/embedded_config.h.in
               ${CMAKE_CURRENT_BINARY_DIR}/generated/daemon/embedded_config.h @ONLY)
# config/cyclonedds-loopback.xml compiled in, as drivers/dds/CMakeLists.txt does for the dds.* keys.
file(READ ${PROJECT_SOURCE_DIR}/config/cyclonedds-loopback.xml ICID_LOOPBACK_XML)
configure_file(${PROJECT_SOURCE_DIR}/drivers/dds/loopback_xml.h.in
               ${CMAKE_CURRENT_BINARY_DIR}/generated/drivers/dds/loopback_xml.h @ONLY)

set(_src ${PROJECT_SOURCE_DIR})
# Sources two targets share, compiled once.
add_library(ici_fuzz_common STATIC ${_src}/config/schema.cpp ${_src}/drivers/plc/modbus_server.cpp)
target_link_libraries(ici_fuzz_common PUBLIC ici_fuzz_flags yaml-cpp spdlog::spdlog PkgConfig::MODBUS Threads::Threads)

# The config loaders: the generic schema, the recon config and the daemon config with the driver key
# declarations it pulls in (the drivers' config files only, not the drivers).
add_executable(fuzz_config fuzz_config.cpp ${_src}/config/recon_config.cpp ${_src}/daemon/daemon_config.cpp
  ${_src}/drivers/camera/camera_config.cpp ${_src}/drivers/encoder/encoder_config.cpp
  ${_src}/drivers/strobe/strobe_config.cpp ${_src}/drivers/dds/dds_config.cpp)
target_include_directories(fuzz_config PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/generated)
target_link_libraries(fuzz_config PRIVATE ici_fuzz_common Eigen3::Eigen opencv_core)

# The ici-scan/1 reader: scan.yaml, frames.csv, PNG headers and frames.
add_executable(fuzz_scan fuzz_scan.cpp ${_src}/core/io/scan_io.cpp)
target_link_libraries(fuzz_scan PRIVATE ici_fuzz_flags yaml-cpp spdlog::spdlog Eigen3::Eigen opencv_core
                      opencv_imgcodecs)

# The Modbus request handler (the server without its sockets).
add_executable(fuzz_modbus fuzz_modbus.cpp)
target_link_libraries(fuzz_modbus PRIVATE ici_fuzz_common)
