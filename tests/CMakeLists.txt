find_package(GTest REQUIRED)
include(GoogleTest)

# photocharge_test(<name> SOURCES ... LINKS ...)
function(photocharge_test name)
  cmake_parse_arguments(ARG "" "" "SOURCES;LINKS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_LINKS} GTest::gtest GTest::gtest_main)
  target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_compile_definitions(${name} PRIVATE
    PHOTOCHARGE_BIN="$<TARGET_FILE:photocharge>"
    PHOTOCHARGE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  add_dependencies(${name} photocharge)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endfunction()

photocharge_test(test_geometry SOURCES test_geometry.cpp LINKS photocharge::io)
photocharge_test(test_cli SOURCES e2e/test_cli_geometry.cpp LINKS photocharge::io)
photocharge_test(test_raytrace SOURCES test_raytrace.cpp LINKS photocharge::raytrace)
photocharge_test(test_raytrace_validation SOURCES validation/test_raytrace_validation.cpp LINKS photocharge::raytrace)
target_include_directories(test_raytrace_validation PRIVATE ${RANDOM123_INCLUDE_DIR})
photocharge_test(test_cli_trace SOURCES e2e/test_cli_trace.cpp LINKS photocharge::io)
photocharge_test(test_emission SOURCES test_emission.cpp LINKS photocharge::emission)
photocharge_test(test_cli_emission SOURCES e2e/test_cli_emission.cpp LINKS photocharge::io)
