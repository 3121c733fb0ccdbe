# photocharge::services — what every long operation runs under: stop requests, warnings, thread
# counts and work over threads, child programs without a shell, and the MPI glue.
photocharge_module(services
  SOURCES src/runtime.cpp src/mpi.cpp
  PUBLIC_LINKS photocharge::io)
if(PHOTOCHARGE_MPI)
  target_link_libraries(photocharge_services PRIVATE MPI::MPI_CXX)
  set_source_files_properties(src/mpi.cpp PROPERTIES COMPILE_DEFINITIONS PHOTOCHARGE_HAVE_MPI)
endif()
