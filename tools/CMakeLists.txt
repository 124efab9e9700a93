# Each tool lives in its own folder with its own CMakeLists.txt; each installs its binary to
# ${CMAKE_INSTALL_BINDIR}, except bench/ (development benchmarks, built but not installed).
include(GNUInstallDirs)
file(GLOB _tool_dirs LIST_DIRECTORIES true CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*)
foreach(_d IN LISTS _tool_dirs)
  if(IS_DIRECTORY ${_d} AND EXISTS ${_d}/CMakeLists.txt)
    add_subdirectory(${_d})
  endif()
endforeach()
