# photocharge::study — the operations the command line, the Python module and C++ users share
# (trace, inspect, capacitance, emission, linearise, simulate, map, systematics, figures), the
# process services they run under, and the end-to-end study with its sweeps and report.
photocharge_module(study
  SOURCES src/runtime.cpp src/mpi.cpp src/operations_trace.cpp src/operations_sensor.cpp src/operations_field.cpp src/operations_electrons.cpp src/operations_emission.cpp src/plots.cpp
          src/absorption_map.cpp src/absorption_tables.cpp src/systematics.cpp src/view.cpp src/markup.cpp
          src/study.cpp src/study_config.cpp src/study_pipeline.cpp src/study_report.cpp src/report_html.cpp src/study_sweep.cpp
  PUBLIC_LINKS photocharge::io photocharge::raytrace photocharge::electrostatics photocharge::photoelectrons photocharge::control)
if(PHOTOCHARGE_MPI)
  target_link_libraries(photocharge_study PRIVATE MPI::MPI_CXX)
  set_source_files_properties(src/mpi.cpp PROPERTIES COMPILE_DEFINITIONS PHOTOCHARGE_HAVE_MPI)
endif()
