# photocharge::electrostatics — the TM's capacitances to every housing surface from the mesh
# (walk on spheres). Closest-point queries go through raytrace's Embree scene.
photocharge_module(electrostatics
  SOURCES src/capacitance.cpp
  PUBLIC_LINKS photocharge::geometry
  PRIVATE_LINKS photocharge::raytrace TBB::tbb)
target_include_directories(photocharge_electrostatics PRIVATE ${RANDOM123_INCLUDE_DIR})
