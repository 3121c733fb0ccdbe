# photocharge::exploration — design exploration on top of any model: quasi-random sampling
# (Boost.Random's Sobol sequence, digitally shifted), input distributions, Sobol sensitivity
# indices with bootstrap intervals, output intervals, and derivative-free optimisation (NLopt's
# C library through its header-only C++ wrapper).
find_package(NLopt REQUIRED CONFIG)
find_package(Boost 1.74 REQUIRED)
photocharge_module(exploration
  SOURCES src/sampling.cpp src/sensitivity.cpp src/optimize.cpp
  PUBLIC_LINKS photocharge::common
  PRIVATE_LINKS NLopt::nlopt Boost::headers)
