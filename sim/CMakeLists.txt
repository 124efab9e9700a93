# ici_sim: the simulator library, the renderer of ici-sim (tools/sim) and of the daemon's simulated camera
# (drivers/camera/sim_camera).
file(GLOB ICI_SIM_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(ici_sim STATIC ${ICI_SIM_SOURCES})
target_include_directories(ici_sim PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(ici_sim PUBLIC ici_core ici_io opencv_imgproc opencv_imgcodecs yaml-cpp Threads::Threads
                              PRIVATE icid_warnings)
