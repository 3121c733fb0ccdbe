configure_file(include/photocharge/apps/version.hpp.in ${CMAKE_CURRENT_BINARY_DIR}/generated/photocharge/apps/version.hpp @ONLY)

# Built-in data tables compiled into the binary (no run-time file dependency).
file(READ ${PROJECT_SOURCE_DIR}/data/gold-JC1972.csv PHOTOCHARGE_GOLD_CSV)
configure_file(src/builtin_data.hpp.in ${CMAKE_CURRENT_BINARY_DIR}/generated/builtin_data.hpp @ONLY)

# photocharge::io — file formats at the edge: TOML and JSON readers/writers.
photocharge_module(io
  SOURCES src/toml_reader.cpp src/files.cpp src/sensor_io.cpp src/absorption_io.cpp src/emission_io.cpp src/scenario_io.cpp
  PUBLIC_LINKS photocharge::geometry photocharge::emission photocharge::control tomlplusplus::tomlplusplus nlohmann_json::nlohmann_json)
target_include_directories(photocharge_io PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_BINARY_DIR}/generated>)

add_executable(photocharge src/main.cpp src/cmd_geometry.cpp src/cmd_inspect.cpp src/cmd_trace.cpp src/cmd_emission.cpp src/cmd_simulate.cpp)
target_compile_options(photocharge PRIVATE -Wall -Wextra -Wpedantic)
target_link_libraries(photocharge PRIVATE photocharge::io photocharge::raytrace CLI11::CLI11)
