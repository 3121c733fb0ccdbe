# photocharge::control — plants, controllers, the closed-loop simulator and its metrics.
photocharge_module(control SOURCES src/signals.cpp src/plant.cpp src/controllers.cpp src/simulator.cpp PUBLIC_LINKS photocharge::emission)
target_include_directories(photocharge_control PRIVATE ${RANDOM123_INCLUDE_DIR})
# One translation unit for the module (CMake's unity build): the simulator's stepping loop sees the
# plants' and the controllers' definitions and inlines them into the loop (what link-time
# optimisation would do, without its link times).
set_target_properties(photocharge_control PROPERTIES UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE 0)
# The ensemble lanes (lanes::vd, four doubles) are passed between functions that the AVX2 and SSE2
# lane kernels inline: GCC's note that such arguments change the ABI without AVX does not apply.
target_compile_options(photocharge_control PRIVATE -Wno-psabi)
