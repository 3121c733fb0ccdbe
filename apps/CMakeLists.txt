configure_file(include/photocharge/apps/version.hpp.in ${CMAKE_CURRENT_BINARY_DIR}/generated/photocharge/apps/version.hpp @ONLY)

# Built-in data compiled into the binary (no run-time file dependency): gold's optical constants,
# the default study's configuration files and the plotting script.
include(cmake_embed.cmake)
set(PHOTOCHARGE_EMBEDDED "")
photocharge_embed(PHOTOCHARGE_EMBEDDED gold_jc1972_csv ${PROJECT_SOURCE_DIR}/data/gold-JC1972.csv)
photocharge_embed(PHOTOCHARGE_EMBEDDED emission_paper_toml ${PROJECT_SOURCE_DIR}/examples/emission-paper.toml)
foreach(s normal variation disturbance normal-noisy variation-noisy disturbance-noisy mrac mrac-noisy)
  string(REPLACE "-" "_" id ${s})
  photocharge_embed(PHOTOCHARGE_EMBEDDED paper_${id}_toml ${PROJECT_SOURCE_DIR}/examples/paper/${s}.toml)
endforeach()
foreach(s normal variation disturbance normal-noisy variation-noisy disturbance-noisy disturbance-saturated)
  string(REPLACE "-" "_" id ${s})
  photocharge_embed(PHOTOCHARGE_EMBEDDED photoemission_${id}_toml ${PROJECT_SOURCE_DIR}/examples/photoemission/${s}.toml)
endforeach()
photocharge_embed(PHOTOCHARGE_EMBEDDED plots_py ${PROJECT_SOURCE_DIR}/apps/plots/plots.py)
configure_file(src/builtin_data.hpp.in ${CMAKE_CURRENT_BINARY_DIR}/generated/builtin_data.hpp @ONLY)

# photocharge::io — file formats at the edge: TOML and JSON readers/writers.
photocharge_module(io
  SOURCES src/toml_reader.cpp src/files.cpp src/sensor_io.cpp src/absorption_io.cpp src/emission_io.cpp src/scenario_io.cpp src/toml_edit.cpp src/absorption_map.cpp src/absorption_tables.cpp src/systematics.cpp src/checkpoint_io.cpp src/capacitance_io.cpp
  PUBLIC_LINKS photocharge::geometry photocharge::raytrace photocharge::emission photocharge::control photocharge::electrostatics tomlplusplus::tomlplusplus nlohmann_json::nlohmann_json)
target_include_directories(photocharge_io PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_BINARY_DIR}/generated>)

# photocharge::cli — the subcommands and the study runner (the binary is main.cpp on top).
add_library(photocharge_cli STATIC src/cli_common.cpp src/cmd_geometry.cpp src/cmd_inspect.cpp src/cmd_trace.cpp src/cmd_map.cpp src/cmd_capacitance.cpp src/cmd_emission.cpp
                                   src/cmd_simulate.cpp src/mpi_support.cpp src/study.cpp src/study_config.cpp src/study_pipeline.cpp src/study_report.cpp src/study_sweep.cpp)
add_library(photocharge::cli ALIAS photocharge_cli)
target_include_directories(photocharge_cli PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_compile_options(photocharge_cli PRIVATE -Wall -Wextra -Wpedantic)
target_link_libraries(photocharge_cli PUBLIC photocharge::io photocharge::raytrace CLI11::CLI11)
if(PHOTOCHARGE_MPI)
  target_link_libraries(photocharge_cli PUBLIC MPI::MPI_CXX)
  target_compile_definitions(photocharge_cli PRIVATE PHOTOCHARGE_HAVE_MPI)
endif()

add_executable(photocharge src/main.cpp)
target_compile_options(photocharge PRIVATE -Wall -Wextra -Wpedantic)
target_link_libraries(photocharge PRIVATE photocharge::cli)
