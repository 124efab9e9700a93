# ici_core: the measurement. Depends on the standard library, Eigen, OpenCV core/imgproc and spdlog only
# (STYLE.md habit 1); the format boundary (yaml-cpp, imgcodecs) is the separate ici_io library below.
file(GLOB ICI_CORE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(ici_core STATIC ${ICI_CORE_SOURCES})
target_include_directories(ici_core PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(ici_core PUBLIC opencv_core opencv_imgproc Eigen3::Eigen spdlog::spdlog Threads::Threads
                               PRIVATE icid_warnings)
target_compile_options(ici_core PRIVATE -march=x86-64-v2)
# The TGV² row kernels vectorise only without errno (std::sqrt) and without trapping math: with traps
# on, GCC will not if-convert the projections' compare (an ordered compare may raise FE_INVALID), and
# the AVX2 and baseline clones of the dual sweep stay scalar. tgv.cpp reads neither errno nor the
# floating-point exception flags.
set_source_files_properties(tgv.cpp PROPERTIES COMPILE_OPTIONS "-fno-math-errno;-fno-trapping-math")
# The matcher's row loops clamp and select floats and take square roots: the same reasons (matcher.cpp
# and matcher_kernels.cpp read neither either). No FMA contraction in the matcher, the window filters and
# the integrator's projection: their AVX-512 clone has FMA, the others do not, and all must give the same
# bits (core/simd_clones.h).
set(ICI_KERNEL_OPTIONS -fno-math-errno -fno-trapping-math -ffp-contract=off)
# The light stack's accumulation (accumulateRow) selects and divides doubles across a row: the same
# options, so that it vectorises and its clones agree.
set_source_files_properties(light_stack.cpp PROPERTIES COMPILE_OPTIONS "${ICI_KERNEL_OPTIONS}")
# GCC's generic tuning emulates AVX2/AVX-512 gathers with scalar loads; the refinement's warp (warpRow)
# gathers its taps and weights, and with the emulation it ran slower than the scalar loop, so GCC builds
# enable the real ones.
set(ICI_MATCHER_OPTIONS ${ICI_KERNEL_OPTIONS})
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  list(APPEND ICI_MATCHER_OPTIONS -mtune-ctrl=use_gather)
endif()
set_source_files_properties(matcher.cpp matcher_kernels.cpp PROPERTIES COMPILE_OPTIONS "${ICI_MATCHER_OPTIONS}")
set_source_files_properties(box_filter.cpp integrator.cpp PROPERTIES COMPILE_OPTIONS "-ffp-contract=off")

file(GLOB ICI_IO_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/io/*.cpp)
add_library(ici_io STATIC ${ICI_IO_SOURCES})
target_link_libraries(ici_io PUBLIC ici_core opencv_imgcodecs yaml-cpp PRIVATE ZLIB::ZLIB icid_warnings)

# Under ThreadSanitizer the per-pixel kernels are left uninstrumented (docs/sanitizers.md): each call
# works on buffers that its own pipeline stage holds, and instrumented they made a daemon test's scan take
# minutes; the hand-over between threads (rings, pools, the pipeline's stages) stays instrumented.
if("thread" IN_LIST ICID_SANITIZE)
  set_property(SOURCE matcher.cpp matcher_kernels.cpp box_filter.cpp tgv.cpp integrator.cpp photometric.cpp
               APPEND PROPERTY COMPILE_OPTIONS -fno-sanitize=thread)
endif()
