cmake_minimum_required(VERSION 3.25)
project(icid VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(ICID_WERROR "Treat warnings as errors" ON)
set(ICID_SANITIZE "" CACHE STRING "Sanitizers to enable, e.g. address;undefined or thread")
option(ICID_BUILD_TESTS "Build the test suite" ON)
option(ICID_BUILD_BENCH "Build the Google Benchmark targets" ON)
option(ICI_FUZZ "Build only the libFuzzer targets in tests/fuzz (clang; the fuzz preset, scripts/fuzz.sh)" OFF)

set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
set(CMAKE_LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)
set(CMAKE_ARCHIVE_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)

add_library(icid_warnings INTERFACE)
# -Wno-restrict: GCC 12 reports false -Wrestrict positives inside libstdc++'s std::string operator+
# at -O3 (GCC bug 105329); the warning finds nothing in our own code.
target_compile_options(icid_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow -Wnon-virtual-dtor
  -Wno-missing-field-initializers $<$<CXX_COMPILER_ID:GNU>:-Wno-restrict> $<$<BOOL:${ICID_WERROR}>:-Werror>)

if(ICID_SANITIZE)
  # Debug information comes from the build type (the asan and tsan presets: -O1 -g1, docs/sanitizers.md).
  string(REPLACE ";" "," _san "${ICID_SANITIZE}")
  # -Wno-maybe-uninitialized: GCC 12 reports false positives inside libstdc++'s <regex> (std::function
  # in regex_automaton.h) once the sanitizers instrument it; the release build keeps the warning.
  add_compile_options(-fsanitize=${_san} -fno-omit-frame-pointer $<$<CXX_COMPILER_ID:GNU>:-Wno-maybe-uninitialized>)
  add_link_options(-fsanitize=${_san})
  # The test presets write every sanitizer report here (log_path), also those of processes whose exit
  # status a test expects to be non-zero; scripts/sanitize.sh fails when any is left.
  file(MAKE_DIRECTORY ${CMAKE_BINARY_DIR}/sanitizer-logs)
endif()

find_package(PkgConfig REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs calib3d photo)
find_package(Eigen3 REQUIRED NO_MODULE)
find_package(spdlog REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(ZLIB REQUIRED) # preview.png's encoder (core/io/preview.cpp)
find_package(Threads REQUIRED)

if(ICI_FUZZ)
  # The fuzz preset builds tests/fuzz and the few sources its targets reach, nothing else.
  add_subdirectory(tests/fuzz)
  return()
endif()

add_subdirectory(core)
add_subdirectory(config)
add_subdirectory(sim)
add_subdirectory(drivers)
add_subdirectory(tools)
foreach(_dir daemon systemd)
  if(EXISTS ${PROJECT_SOURCE_DIR}/${_dir}/CMakeLists.txt)
    add_subdirectory(${_dir})
  endif()
endforeach()

if(ICID_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  add_subdirectory(tests)
endif()
