cmake_minimum_required(VERSION 3.20)
project(photocharge VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "" FORCE)
endif()

option(PHOTOCHARGE_TESTS "Build the tests" ON)
option(PHOTOCHARGE_BENCHMARKS "Build the Google Benchmark programs" ON)
option(PHOTOCHARGE_SANITIZE "Build with AddressSanitizer and UBSan" OFF)

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
endif()

if(PHOTOCHARGE_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

# Eigen must come before CGAL (CGAL's own FindEigen3 otherwise hides the imported target).
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(CGAL REQUIRED)
find_package(assimp REQUIRED)
find_package(embree 3 REQUIRED)
find_package(TBB REQUIRED)
find_package(tomlplusplus REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_path(RANDOM123_INCLUDE_DIR Random123/philox.h REQUIRED)

include(cmake/photocharge_module.cmake)

add_subdirectory(geometry)
add_subdirectory(raytrace)
add_subdirectory(emission)
add_subdirectory(control)
add_subdirectory(apps)

if(PHOTOCHARGE_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

if(PHOTOCHARGE_BENCHMARKS)
  find_package(benchmark REQUIRED)
  add_executable(photocharge_benchmarks bench/bench_main.cpp)
  target_link_libraries(photocharge_benchmarks PRIVATE photocharge::control photocharge::raytrace benchmark::benchmark)
endif()
