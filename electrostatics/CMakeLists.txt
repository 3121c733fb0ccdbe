# photocharge::electrostatics — the TM's capacitances to every housing surface from the mesh
# (walk on spheres; closest-point queries go through raytrace's Embree scene) and the sensor's
# field by finite elements on a tetrahedral mesh of the gap (CHOLMOD through Eigen).
photocharge_module(electrostatics
  SOURCES src/capacitance.cpp src/field_mesh.cpp src/field_fem.cpp src/field_eval.cpp
  PUBLIC_LINKS photocharge::geometry
  PRIVATE_LINKS photocharge::raytrace TBB::tbb ${CHOLMOD_LIBRARY})
target_include_directories(photocharge_electrostatics PRIVATE ${RANDOM123_INCLUDE_DIR} ${CHOLMOD_INCLUDE_DIR})
