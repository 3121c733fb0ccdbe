# photocharge::io — photocharge's files at the edge: TOML and JSON readers (every key range- and
# finiteness-checked) and writers, output sets committed together, the built-in data.
photocharge_module(io
  SOURCES src/toml_reader.cpp src/toml_edit.cpp src/files.cpp src/sensor_io.cpp src/grs_io.cpp src/absorption_io.cpp src/emission_io.cpp src/scenario_io.cpp
          src/checkpoint_io.cpp src/capacitance_io.cpp src/field_io.cpp src/systematics_io.cpp
  PUBLIC_LINKS photocharge::geometry photocharge::raytrace photocharge::emission photocharge::control photocharge::electrostatics tomlplusplus::tomlplusplus nlohmann_json::nlohmann_json)
# version.hpp (installed) and builtin_data.hpp (the embedded files; for the rooms' sources only).
target_include_directories(photocharge_io PUBLIC $<BUILD_INTERFACE:${PHOTOCHARGE_GENERATED}>)
