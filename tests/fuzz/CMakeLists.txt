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
add_library(ici_fuzz_common STATIC ${_src}/config/schema.cpp ${_src}/drivers/plc/modbus_request_handler.cpp)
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

# ici-sub's sample decoding (and ici-web's LiveView as its observer): idlc's C for the three topic types (as drivers/dds/CMakeLists.txt generates
# it; descriptors only, compiled without instrumentation), Cyclone's deserializer from the installed
# libddsc, then ici-sub's handler, checks and assembler, instrumented.
find_package(CycloneDDS REQUIRED)
find_program(ICI_IDLC idlc REQUIRED)
set(_idl_dir ${_src}/drivers/dds/idl)
set(_gen_dir ${CMAKE_CURRENT_BINARY_DIR}/generated)
set(_gen_sources)
foreach(_idl icid/v1/common icid/v1/tile icid/v1/scan_event icid/v1/health)
  get_filename_component(_sub ${_idl} DIRECTORY)
  add_custom_command(
    OUTPUT ${_gen_dir}/${_idl}.c ${_gen_dir}/${_idl}.h
    COMMAND ${CMAKE_COMMAND} -E make_directory ${_gen_dir}/${_sub}
    COMMAND ${ICI_IDLC} -I ${_idl_dir} -b ${_idl_dir} -o ${_gen_dir} ${_idl_dir}/${_idl}.idl
    DEPENDS ${_idl_dir}/${_idl}.idl ${_idl_dir}/icid/v1/common.idl
    COMMENT "idlc ${_idl}.idl"
    VERBATIM)
  list(APPEND _gen_sources ${_gen_dir}/${_idl}.c)
endforeach()
add_library(ici_fuzz_dds_types STATIC ${_gen_sources})
set_target_properties(ici_fuzz_dds_types PROPERTIES LINKER_LANGUAGE C)
target_include_directories(ici_fuzz_dds_types PUBLIC ${_gen_dir})
target_link_libraries(ici_fuzz_dds_types PUBLIC CycloneDDS::ddsc)

add_executable(fuzz_sub fuzz_sub.cpp ${_src}/tools/sub/sample_handler.cpp ${_src}/tools/sub/scan_assembler.cpp
  ${_src}/drivers/dds/sample_check.cpp ${_src}/drivers/dds/cdr_sample.cpp ${_src}/core/io/result_io.cpp
  ${_src}/core/io/file_batch.cpp ${_src}/core/io/tile_dirs.cpp ${_src}/core/io/scan_io.cpp
  ${_src}/core/result_assembler.cpp ${_src}/core/io/preview.cpp ${_src}/core/verdict.cpp ${_src}/tools/web/live_view.cpp ${_src}/tools/web/metrics.cpp)
target_link_libraries(fuzz_sub PRIVATE ici_fuzz_flags ici_fuzz_dds_types yaml-cpp spdlog::spdlog Eigen3::Eigen
                      opencv_core opencv_imgproc opencv_imgcodecs ZLIB::ZLIB)
