# photocharge::operations — one call per operation, shared by the command line, the Python module,
# the study and C++ users: trace, inspect, capacitance, field, electrons, emission, linearize,
# simulate, each writing the same files for the same inputs.
photocharge_module(operations
  SOURCES src/trace.cpp src/sensor.cpp src/field.cpp src/electrons.cpp src/electron_inputs.cpp src/electron_outputs.cpp src/emission.cpp
  PUBLIC_LINKS photocharge::products photocharge::services photocharge::io photocharge::raytrace photocharge::electrostatics photocharge::photoelectrons photocharge::control)
