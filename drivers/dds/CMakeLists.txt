# ici_dds: the DDS side of the daemon and its subscribers (docs/dds.md). The IDL under idl/ is the public
# contract; idlc turns it into C (compiled as C, never committed) at build time. Cyclone DDS is linked
# here only: the pipeline sees the bus-neutral Publisher interface (publisher.h, STYLE.md habit 1).
find_package(CycloneDDS REQUIRED)
# The Debian package ships idlc as a program, not an imported target.
find_program(ICI_IDLC idlc REQUIRED)

set(_idl_dir ${CMAKE_CURRENT_SOURCE_DIR}/idl)
set(_gen_dir ${CMAKE_CURRENT_BINARY_DIR}/generated)
set(ICI_DDS_IDL icid/v1/common icid/v1/tile icid/v1/scan_event icid/v1/health ros2/std_msgs_header ros2/sensor_msgs_image
    ros2/sensor_msgs_point_cloud2)
set(_gen_sources)
foreach(_idl IN LISTS ICI_DDS_IDL)
  get_filename_component(_sub ${_idl} DIRECTORY)
  set(_c ${_gen_dir}/${_idl}.c)
  set(_h ${_gen_dir}/${_idl}.h)
  add_custom_command(
    OUTPUT ${_c} ${_h}
    COMMAND ${CMAKE_COMMAND} -E make_directory ${_gen_dir}/${_sub}
    COMMAND ${ICI_IDLC} -I ${_idl_dir} -b ${_idl_dir} -o ${_gen_dir} ${_idl_dir}/${_idl}.idl
    DEPENDS ${_idl_dir}/${_idl}.idl ${_idl_dir}/icid/v1/common.idl ${_idl_dir}/ros2/std_msgs_header.idl
    COMMENT "idlc ${_idl}.idl"
    VERBATIM)
  list(APPEND _gen_sources ${_c})
endforeach()

# The generated C: its own library, compiled as C without the project's warning flags (not our code).
add_library(ici_dds_types STATIC ${_gen_sources})
set_target_properties(ici_dds_types PROPERTIES LINKER_LANGUAGE C POSITION_INDEPENDENT_CODE ON)
target_include_directories(ici_dds_types PUBLIC ${_gen_dir})
target_link_libraries(ici_dds_types PUBLIC CycloneDDS::ddsc)

# config/cyclonedds-loopback.xml compiled in as the default DDS configuration.
file(READ ${PROJECT_SOURCE_DIR}/config/cyclonedds-loopback.xml ICID_LOOPBACK_XML)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/config/cyclonedds-loopback.xml)
configure_file(loopback_xml.h.in ${CMAKE_CURRENT_BINARY_DIR}/include/drivers/dds/loopback_xml.h @ONLY)

# ici_dds_config: the dds.* keys, no DDS library (the daemon config links it).
add_library(ici_dds_config STATIC dds_config.cpp)
target_include_directories(ici_dds_config PUBLIC ${PROJECT_SOURCE_DIR} PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/include)
target_link_libraries(ici_dds_config PUBLIC ici_config PRIVATE icid_warnings)

add_library(ici_dds STATIC dds_entities.cpp dds_publisher.cpp ros2_messages.cpp sample_check.cpp cdr_sample.cpp
            subscriber.cpp)
target_include_directories(ici_dds PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(ici_dds PUBLIC ici_dds_config ici_dds_types ici_core ici_io spdlog::spdlog PRIVATE icid_warnings)
