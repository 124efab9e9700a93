# The concurrency primitives (core/spsc_ring.h, core/slot_pool.h, core/frame_pool.h, core/doorbell.h): edge cases,
# construction/destruction counts, allocation counts and multi-thread stress tests (run them under the
# tsan preset too: cmake --preset tsan && cmake --build build-tsan --target test_spsc_ring test_frame_pool).
ici_add_unit_test(test_spsc_ring SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_spsc_ring.cpp
                  LIBS ici_core ici_test_alloc LABELS concurrency sanitize-tsan)
ici_add_unit_test(test_frame_pool SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_frame_pool.cpp
                  LIBS ici_core ici_test_alloc LABELS concurrency sanitize-tsan)
ici_add_unit_test(test_alloc_counter SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_alloc_counter.cpp
                  LIBS ici_core ici_test_alloc LABELS sanitize-tsan)
ici_add_unit_test(test_doorbell SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_doorbell.cpp
                  LIBS ici_core LABELS concurrency sanitize-tsan)
