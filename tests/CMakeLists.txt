find_package(GTest REQUIRED)
include(GoogleTest)

# photocharge_test(<name> SOURCES ... LINKS ... [LABEL unit|validation|e2e])
function(photocharge_test name)
  cmake_parse_arguments(ARG "" "LABEL" "SOURCES;LINKS" ${ARGN})
  if(NOT ARG_LABEL)
    if(name MATCHES "^test_cli")
      set(ARG_LABEL e2e)
    elseif(name MATCHES "validation")
      set(ARG_LABEL validation)
    else()
      set(ARG_LABEL unit)
    endif()
  endif()
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_LINKS} GTest::gtest GTest::gtest_main)
  target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_compile_definitions(${name} PRIVATE
    PHOTOCHARGE_BIN="$<TARGET_FILE:photocharge>"
    PHOTOCHARGE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  add_dependencies(${name} photocharge)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 900 LABELS ${ARG_LABEL})
endfunction()

photocharge_test(test_geometry SOURCES test_geometry.cpp LINKS photocharge::io)
photocharge_test(test_cli SOURCES e2e/test_cli_geometry.cpp LINKS photocharge::io)
photocharge_test(test_raytrace SOURCES test_raytrace.cpp LINKS photocharge::raytrace)
photocharge_test(test_raytrace_validation SOURCES validation/test_raytrace_validation.cpp LINKS photocharge::raytrace)
target_include_directories(test_raytrace_validation PRIVATE ${RANDOM123_INCLUDE_DIR})
# The capacitance against closed forms needs 1e5-1e6 walks a case: release tree only (label
# "slow", not in the sanitizer run); test_electrostatics runs the same code on a few thousand
# walks under the sanitizers.
photocharge_test(test_capacitance_validation SOURCES validation/test_capacitance_validation.cpp LINKS photocharge::electrostatics LABEL slow)
photocharge_test(test_electrostatics SOURCES test_electrostatics.cpp LINKS photocharge::electrostatics)
photocharge_test(test_cli_capacitance SOURCES e2e/test_cli_capacitance.cpp LINKS photocharge::io)
photocharge_test(test_cli_checks SOURCES e2e/test_cli_checks.cpp LINKS photocharge::io)
photocharge_test(test_cli_trace SOURCES e2e/test_cli_trace.cpp LINKS photocharge::io)
photocharge_test(test_emission SOURCES test_emission.cpp LINKS photocharge::emission)
photocharge_test(test_cli_emission SOURCES e2e/test_cli_emission.cpp LINKS photocharge::io)
photocharge_test(test_control SOURCES test_control.cpp LINKS photocharge::control)
photocharge_test(test_cli_simulate SOURCES e2e/test_cli_simulate.cpp LINKS photocharge::io)
photocharge_test(test_cli_run SOURCES e2e/test_cli_run.cpp LINKS photocharge::io)
photocharge_test(test_cli_hostile SOURCES e2e/test_cli_hostile.cpp LINKS photocharge::io)
photocharge_test(test_cli_interrupt SOURCES e2e/test_cli_interrupt.cpp LINKS photocharge::io)
# The paper's verdicts at full length: run by scripts/test in the release tree (label "paper"),
# not in the sanitizer tree (minutes there).
photocharge_test(test_paper_verdicts SOURCES validation/test_paper_verdicts.cpp LINKS photocharge::io LABEL paper)
photocharge_test(test_fuzz_regressions SOURCES test_fuzz_regressions.cpp LINKS photocharge::cli)
