# photocharge::cli — the command line: subcommands and their options (CLI11); the binary
# `photocharge` is src/main.cpp on top (error lines, exit codes, signals, MPI start and end).
photocharge_module(cli
  SOURCES src/options.cpp src/cmd_geometry.cpp src/cmd_inspect.cpp src/cmd_trace.cpp src/cmd_map.cpp src/cmd_view.cpp src/cmd_capacitance.cpp src/cmd_field.cpp src/cmd_electrons.cpp src/cmd_emission.cpp
          src/cmd_simulate.cpp src/cmd_run.cpp src/cmd_optimize.cpp src/cmd_sensitivity.cpp
  PUBLIC_LINKS photocharge::study CLI11::CLI11)

add_executable(photocharge src/main.cpp)
target_compile_options(photocharge PRIVATE -Wall -Wextra -Wpedantic)
target_link_libraries(photocharge PRIVATE photocharge::cli)
