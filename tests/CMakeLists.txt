find_package(GTest REQUIRED)
include(GoogleTest)

# photocharge_test(<name> SOURCES ... LINKS ... [LABEL unit|validation|e2e] [COST seconds])
# COST: about how long the executable's longest test runs, so that a fresh tree (no
# CTestCostData.txt yet) starts the long tests first and -j does not end on one of them.
function(photocharge_test name)
  cmake_parse_arguments(ARG "" "LABEL;COST" "SOURCES;LINKS" ${ARGN})
  if(NOT ARG_COST)
    set(ARG_COST 0)
  endif()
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
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 900 LABELS ${ARG_LABEL} COST ${ARG_COST}
                       ENVIRONMENT "PHOTOCHARGE_VALIDATION_DIR=${CMAKE_BINARY_DIR}/Testing/validation")
endfunction()

photocharge_test(test_geometry SOURCES test_geometry.cpp LINKS photocharge::io)
photocharge_test(test_cli SOURCES e2e/test_cli_geometry.cpp LINKS photocharge::io)
photocharge_test(test_raytrace SOURCES test_raytrace.cpp LINKS photocharge::raytrace)
photocharge_test(test_raytrace_validation SOURCES validation/test_raytrace_validation.cpp LINKS photocharge::raytrace)
target_include_directories(test_raytrace_validation PRIVATE ${RANDOM123_INCLUDE_DIR})
# The capacitance against closed forms needs 1e5-1e6 walks a case: release tree only (label
# "slow", not in the sanitizer run); test_electrostatics runs the same code on a few thousand
# walks under the sanitizers.
photocharge_test(test_capacitance_validation SOURCES validation/test_capacitance_validation.cpp LINKS photocharge::electrostatics LABEL slow COST 27)
# The field against closed forms and the walk on spheres: meshes of 1e5 tetrahedra (release only).
photocharge_test(test_field_validation SOURCES validation/test_field_validation.cpp LINKS photocharge::study LABEL slow COST 150)
# Photoelectrons through the field against closed forms (release only).
photocharge_test(test_electron_validation SOURCES validation/test_electron_validation.cpp LINKS photocharge::study LABEL slow COST 30)
photocharge_test(test_electron_reflection SOURCES validation/test_electron_reflection.cpp LINKS photocharge::study LABEL slow COST 20)
# Flights through a changing field against closed forms (small meshes: every tree).
photocharge_test(test_electron_drive SOURCES validation/test_electron_drive.cpp LINKS photocharge::photoelectrons)
photocharge_test(test_electrostatics SOURCES test_electrostatics.cpp LINKS photocharge::electrostatics)
photocharge_test(test_cli_capacitance SOURCES e2e/test_cli_capacitance.cpp LINKS photocharge::io)
photocharge_test(test_cli_field SOURCES e2e/test_cli_field.cpp LINKS photocharge::io COST 45)
photocharge_test(test_cli_electrons SOURCES e2e/test_cli_electrons.cpp LINKS photocharge::io COST 38)
photocharge_test(test_cli_discretisation SOURCES e2e/test_cli_discretisation.cpp LINKS photocharge::io LABEL slow COST 150)
photocharge_test(test_cli_checks SOURCES e2e/test_cli_checks.cpp LINKS photocharge::io)
photocharge_test(test_cli_trace SOURCES e2e/test_cli_trace.cpp LINKS photocharge::io)
photocharge_test(test_emission SOURCES test_emission.cpp LINKS photocharge::emission)
photocharge_test(test_cli_emission SOURCES e2e/test_cli_emission.cpp LINKS photocharge::io)
photocharge_test(test_control SOURCES test_control.cpp LINKS photocharge::control)
photocharge_test(test_exploration SOURCES test_exploration.cpp LINKS photocharge::exploration)
photocharge_test(test_cli_simulate SOURCES e2e/test_cli_simulate.cpp LINKS photocharge::io)
photocharge_test(test_cli_run SOURCES e2e/test_cli_run.cpp LINKS photocharge::io COST 50)
photocharge_test(test_cli_sweep SOURCES e2e/test_cli_sweep.cpp LINKS photocharge::io COST 35)
photocharge_test(test_cli_map SOURCES e2e/test_cli_map.cpp LINKS photocharge::io)
photocharge_test(test_cli_systematics SOURCES e2e/test_cli_systematics.cpp LINKS photocharge::io COST 60)
photocharge_test(test_cli_uncertainty SOURCES e2e/test_cli_uncertainty.cpp LINKS photocharge::io COST 70)
photocharge_test(test_cli_optimize SOURCES e2e/test_cli_optimize.cpp LINKS photocharge::io COST 40)
photocharge_test(test_cli_sensitivity SOURCES e2e/test_cli_sensitivity.cpp LINKS photocharge::io COST 40)
photocharge_test(test_cli_hostile SOURCES e2e/test_cli_hostile.cpp LINKS photocharge::io COST 40)
photocharge_test(test_cli_interrupt SOURCES e2e/test_cli_interrupt.cpp LINKS photocharge::io COST 30)
photocharge_test(test_cli_transactions SOURCES e2e/test_cli_transactions.cpp LINKS photocharge::io COST 80)
# The dependency rule of DESIGN.md's module table, from the code's own includes.
add_test(NAME Layers.IncludesFollowTheModuleTable COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/scripts/check_layers.py ${PROJECT_SOURCE_DIR})
set_tests_properties(Layers.IncludesFollowTheModuleTable PROPERTIES LABELS unit)
# The documentation describes the product: no tracker issue numbers or accounts of earlier builds
# (the checker's own fixture shows it catches them).
add_test(NAME Docs.NoDevelopmentHistoryInTheReadmeOrTheSite
         COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/docs/check_history.py ${PROJECT_SOURCE_DIR}/README.md ${PROJECT_SOURCE_DIR}/docs)
add_test(NAME Docs.TheHistoryCheckCatchesItsFixture COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/docs/check_history.py --self-test)
set_tests_properties(Docs.NoDevelopmentHistoryInTheReadmeOrTheSite Docs.TheHistoryCheckCatchesItsFixture PROPERTIES LABELS unit)
# The marked command blocks of the README and the tutorials, run, their output compared with what
# the page shows (the runner's own fixture shows a changed output is caught).
add_test(NAME Docs.TheBlockRunnerCatchesAChangedOutput COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/docs/run_blocks.py $<TARGET_FILE:photocharge> --self-test)
add_test(NAME Docs.TheReadmeTourPrintsWhatItShows COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/docs/run_blocks.py $<TARGET_FILE:photocharge> ${PROJECT_SOURCE_DIR}/README.md)
set_tests_properties(Docs.TheBlockRunnerCatchesAChangedOutput PROPERTIES LABELS unit)
set_tests_properties(Docs.TheReadmeTourPrintsWhatItShows PROPERTIES LABELS e2e COST 45)
# The tutorials' marked blocks (commands, files, Python), each page in its own fresh folder with a
# link to the examples.
foreach(page redesign review closed-loop)
  add_test(NAME Docs.Tutorial.${page}
           COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/docs/run_blocks.py $<TARGET_FILE:photocharge>
                   --source ${PROJECT_SOURCE_DIR} ${PROJECT_SOURCE_DIR}/docs/tutorials/${page}.md)
  set_tests_properties(Docs.Tutorial.${page} PROPERTIES LABELS e2e COST 60 TIMEOUT 900)
endforeach()
# The figures plots.py draws on its reused closed-loop and map templates, byte for byte those of a
# new figure.
add_test(NAME Plots.FiguresOnATemplateEqualNewFigures
         COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/plots/check_templates.py $<TARGET_FILE:photocharge> ${PROJECT_SOURCE_DIR})
set_tests_properties(Plots.FiguresOnATemplateEqualNewFigures PROPERTIES LABELS e2e)
# The default sensor's unfolded maps: every text at least 8 pt at the figure's size, no two names
# on a map overlapping.
add_test(NAME Plots.TheMapsTextsAreAtLeast8PtAndTheirNamesDoNotOverlap
         COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/plots/check_label_sizes.py $<TARGET_FILE:photocharge> ${PROJECT_SOURCE_DIR})
set_tests_properties(Plots.TheMapsTextsAreAtLeast8PtAndTheirNamesDoNotOverlap PROPERTIES LABELS e2e)
# The 3-D view in headless Chromium (screenshots in Testing/artefacts/view).
add_test(NAME Web.TheViewLoadsOfflineShowsTheBrightestFaceAndNamesItOnHover
         COMMAND bash ${PROJECT_SOURCE_DIR}/tests/web/check_view.sh $<TARGET_FILE:photocharge> ${PROJECT_SOURCE_DIR} ${CMAKE_BINARY_DIR}/Testing/artefacts/view)
set_tests_properties(Web.TheViewLoadsOfflineShowsTheBrightestFaceAndNamesItOnHover PROPERTIES LABELS e2e)
add_test(NAME Web.TheReportLoadsOfflineWithItsViewAndSortsATable
         COMMAND bash ${PROJECT_SOURCE_DIR}/tests/web/check_report.sh $<TARGET_FILE:photocharge> ${PROJECT_SOURCE_DIR} ${CMAKE_BINARY_DIR}/Testing/artefacts/report)
set_tests_properties(Web.TheReportLoadsOfflineWithItsViewAndSortsATable PROPERTIES LABELS e2e)
# The paper's verdicts at full length: run by scripts/test in the release tree (label "paper"),
# not in the sanitizer tree (minutes there).
photocharge_test(test_paper_verdicts SOURCES validation/test_paper_verdicts.cpp LINKS photocharge::io LABEL paper)
photocharge_test(test_fuzz_regressions SOURCES test_fuzz_regressions.cpp LINKS photocharge::study)
photocharge_test(test_operations SOURCES test_operations.cpp LINKS photocharge::study)

# Python (label "python"): the pytest suite, the notebook executed headless, and the installed
# package (cmake --install, a find_package consumer, the installed Python module).
if(TARGET photocharge_python)
  set(photocharge_py_env "PYTHONPATH=${CMAKE_BINARY_DIR}/python" "PHOTOCHARGE_BIN=$<TARGET_FILE:photocharge>"
                         "PHOTOCHARGE_SOURCE=${PROJECT_SOURCE_DIR}" "MPLBACKEND=Agg")
  add_test(NAME Python.pytest COMMAND ${Python3_EXECUTABLE} -m pytest -q -p no:cacheprovider ${PROJECT_SOURCE_DIR}/python/tests)
  set_tests_properties(Python.pytest PROPERTIES ENVIRONMENT "${photocharge_py_env}" TIMEOUT 900 LABELS python COST 60)
  add_test(NAME Docs.Tutorial.python
           COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/docs/run_blocks.py $<TARGET_FILE:photocharge>
                   --source ${PROJECT_SOURCE_DIR} ${PROJECT_SOURCE_DIR}/docs/tutorials/python.md)
  set_tests_properties(Docs.Tutorial.python PROPERTIES ENVIRONMENT "PYTHONPATH=${CMAKE_BINARY_DIR}/python" LABELS python TIMEOUT 900)
  file(MAKE_DIRECTORY ${CMAKE_BINARY_DIR}/notebook)
  add_test(NAME Python.notebook
           COMMAND ${Python3_EXECUTABLE} -m nbconvert --to notebook --execute --ExecutePreprocessor.timeout=600
                   --output-dir ${CMAKE_BINARY_DIR}/notebook ${PROJECT_SOURCE_DIR}/examples/notebooks/redesign.ipynb
           WORKING_DIRECTORY ${PROJECT_SOURCE_DIR}/examples/notebooks)
  # The kernel's own inline backend (no MPLBACKEND), so that the figures are in the executed notebook.
  set_tests_properties(Python.notebook PROPERTIES ENVIRONMENT "PYTHONPATH=${CMAKE_BINARY_DIR}/python" TIMEOUT 900 LABELS python)
  add_test(NAME Install.FindPackageConsumerAndPythonFromThePrefix
           COMMAND bash ${PROJECT_SOURCE_DIR}/tests/install/check_install.sh ${CMAKE_BINARY_DIR} ${PROJECT_SOURCE_DIR} ${Python3_EXECUTABLE})
  set_tests_properties(Install.FindPackageConsumerAndPythonFromThePrefix PROPERTIES TIMEOUT 900 LABELS python)
endif()

# MPI (label "mpi"): traces and ensembles on 2 and 3 ranks against one process, a killed rank,
# bad input under mpirun.
if(PHOTOCHARGE_MPI)
  find_program(PHOTOCHARGE_MPIRUN mpirun)
  if(PHOTOCHARGE_MPIRUN)
    add_test(NAME Mpi.RanksGiveTheOneProcessResultsAndFailTogether
             COMMAND bash ${PROJECT_SOURCE_DIR}/tests/mpi/check_mpi.sh $<TARGET_FILE:photocharge> ${Python3_EXECUTABLE})
    set_tests_properties(Mpi.RanksGiveTheOneProcessResultsAndFailTogether PROPERTIES TIMEOUT 900 LABELS mpi COST 65)
    add_test(NAME Docs.Tutorial.mpi
             COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/docs/run_blocks.py $<TARGET_FILE:photocharge>
                     --source ${PROJECT_SOURCE_DIR} ${PROJECT_SOURCE_DIR}/docs/tutorials/mpi.md)
    set_tests_properties(Docs.Tutorial.mpi PROPERTIES LABELS mpi TIMEOUT 900)
  endif()
endif()
