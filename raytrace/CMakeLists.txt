# photocharge::raytrace — Monte Carlo UV transport. Embree is reached only from embree_scene.cpp.
photocharge_module(raytrace
  SOURCES src/optics.cpp src/sampling.cpp src/tracer.cpp src/tallies.cpp src/embree_scene.cpp
  PUBLIC_LINKS photocharge::geometry
  PRIVATE_LINKS embree TBB::tbb)
target_include_directories(photocharge_raytrace PRIVATE ${RANDOM123_INCLUDE_DIR})
target_compile_options(photocharge_raytrace PRIVATE -fno-math-errno)
