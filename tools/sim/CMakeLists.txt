# ici_sim: the renderer (also the daemon's simulated camera); ici-sim: the command-line simulator.
file(GLOB ICI_SIM_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(REMOVE_ITEM ICI_SIM_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/main.cpp)
add_library(ici_sim STATIC ${ICI_SIM_SOURCES})
target_include_directories(ici_sim PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(ici_sim PUBLIC ici_core ici_io opencv_imgproc opencv_imgcodecs yaml-cpp Threads::Threads
                              PRIVATE icid_warnings)

add_executable(ici-sim main.cpp)
target_link_libraries(ici-sim PRIVATE ici_sim icid_warnings)
install(TARGETS ici-sim RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
