# photocharge::photoelectrons — photoelectrons through the sensor's field: emission sites, launches
# from counter-based random numbers, exact flights on the field's tetrahedra, fates and rates.
photocharge_module(photoelectrons
  SOURCES src/ensemble.cpp src/flight.cpp src/surface.cpp src/tallies.cpp
  PUBLIC_LINKS photocharge::electrostatics photocharge::emission
  PRIVATE_LINKS TBB::tbb)
target_include_directories(photocharge_photoelectrons PRIVATE ${RANDOM123_INCLUDE_DIR})
