# photocharge::control — plants, controllers, the closed-loop simulator and its metrics.
photocharge_module(control SOURCES src/signals.cpp src/plant.cpp src/controllers.cpp src/simulator.cpp PUBLIC_LINKS photocharge::emission)
target_include_directories(photocharge_control PRIVATE ${RANDOM123_INCLUDE_DIR})
