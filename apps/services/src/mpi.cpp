#include "photocharge/services/mpi.hpp"

#include <chrono>
#include <cstdlib>
#include <stdexcept>
#include <thread>

#ifdef PHOTOCHARGE_HAVE_MPI
#include <mpi.h>
#endif

namespace photocharge::services::mpi {

namespace {
[[maybe_unused]] bool g_active = false;  // unused without MPI
int g_rank = 0, g_size = 1;

bool started_by_a_launcher() {
  for (const char* v : {"OMPI_COMM_WORLD_SIZE", "PMIX_RANK", "PMI_SIZE", "SLURM_STEP_NUM_TASKS"})
    if (std::getenv(v)) return true;
  return false;
}

#ifdef PHOTOCHARGE_HAVE_MPI
void check(int rc, const char* what) {
  if (rc != MPI_SUCCESS) throw std::runtime_error(std::string("MPI: ") + what + " failed");
}
#endif
}  // namespace

bool built_with_mpi() {
#ifdef PHOTOCHARGE_HAVE_MPI
  return true;
#else
  return false;
#endif
}

void init(int* argc, char*** argv) {
#ifdef PHOTOCHARGE_HAVE_MPI
  if (!started_by_a_launcher()) return;
  int provided = 0;
  check(MPI_Init_thread(argc, argv, MPI_THREAD_FUNNELED, &provided), "MPI_Init_thread");
  // Errors come back as codes (turned into exceptions), not as an abort inside MPI.
  MPI_Comm_set_errhandler(MPI_COMM_WORLD, MPI_ERRORS_RETURN);
  MPI_Comm_rank(MPI_COMM_WORLD, &g_rank);
  MPI_Comm_size(MPI_COMM_WORLD, &g_size);
  g_active = true;
#else
  (void)argc;
  (void)argv;
  (void)started_by_a_launcher;
#endif
}

void finalize() {
#ifdef PHOTOCHARGE_HAVE_MPI
  if (g_active && g_size > 1) {
    // A rank that is done waits here for the others (rank 0 still writes the outputs and draws
    // the figures) asleep: MPI_Finalize's own wait, like any blocking MPI call, polls and keeps a
    // core busy that rank 0's figures need.
    MPI_Request request;
    if (MPI_Ibarrier(MPI_COMM_WORLD, &request) == MPI_SUCCESS) {
      int done = 0;
      while (MPI_Test(&request, &done, MPI_STATUS_IGNORE) == MPI_SUCCESS && !done)
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
  }
  if (g_active) MPI_Finalize();
  g_active = false;
#endif
}

void abort_job(int code) {
#ifdef PHOTOCHARGE_HAVE_MPI
  if (g_active) MPI_Abort(MPI_COMM_WORLD, code);
#endif
  std::_Exit(code);
}

int rank() { return g_rank; }
int size() { return g_size; }

#ifdef PHOTOCHARGE_HAVE_MPI
namespace {
template <class T>
void sum_in_place(std::vector<T>& v, MPI_Datatype type) {
  if (g_size > 1) check(MPI_Allreduce(MPI_IN_PLACE, v.data(), static_cast<int>(v.size()), type, MPI_SUM, MPI_COMM_WORLD), "MPI_Allreduce");
}
}  // namespace
void sum(std::vector<double>& v) { sum_in_place(v, MPI_DOUBLE); }
void sum(std::vector<int64_t>& v) { sum_in_place(v, MPI_INT64_T); }
#else
void sum(std::vector<double>&) {}
void sum(std::vector<int64_t>&) {}
#endif

long long max(long long v) {
#ifdef PHOTOCHARGE_HAVE_MPI
  if (g_size > 1) check(MPI_Allreduce(MPI_IN_PLACE, &v, 1, MPI_LONG_LONG, MPI_MAX, MPI_COMM_WORLD), "MPI_Allreduce");
#endif
  return v;
}

std::vector<std::string> gather(const std::string& mine) {
  if (g_size == 1) return {mine};
#ifdef PHOTOCHARGE_HAVE_MPI
  const int n = static_cast<int>(mine.size());
  std::vector<int> sizes(g_rank == 0 ? static_cast<std::size_t>(g_size) : 0);
  check(MPI_Gather(&n, 1, MPI_INT, sizes.data(), 1, MPI_INT, 0, MPI_COMM_WORLD), "MPI_Gather");
  std::vector<int> offsets(sizes.size(), 0);
  std::string all;
  if (g_rank == 0) {
    long long total = 0;
    for (std::size_t r = 0; r < sizes.size(); ++r) {
      offsets[r] = static_cast<int>(total);
      total += sizes[r];
    }
    if (total > 2000000000LL) throw std::runtime_error("MPI: more than 2 GB gathered");
    all.resize(static_cast<std::size_t>(total));
  }
  check(MPI_Gatherv(mine.data(), n, MPI_CHAR, all.data(), sizes.data(), offsets.data(), MPI_CHAR, 0, MPI_COMM_WORLD), "MPI_Gatherv");
  std::vector<std::string> out;
  if (g_rank == 0)
    for (std::size_t r = 0; r < sizes.size(); ++r) out.push_back(all.substr(static_cast<std::size_t>(offsets[r]), static_cast<std::size_t>(sizes[r])));
  return out;
#else
  return {mine};
#endif
}

std::vector<double> gather_all(const std::vector<double>& mine) {
  if (g_size == 1) return mine;
#ifdef PHOTOCHARGE_HAVE_MPI
  if (mine.size() > 250000000) throw std::runtime_error("MPI: more than 2 GB gathered");
  const int n = static_cast<int>(mine.size());
  std::vector<int> sizes(static_cast<std::size_t>(g_size)), offsets(static_cast<std::size_t>(g_size), 0);
  check(MPI_Allgather(&n, 1, MPI_INT, sizes.data(), 1, MPI_INT, MPI_COMM_WORLD), "MPI_Allgather");
  long long total = 0;
  for (std::size_t r = 0; r < sizes.size(); ++r) {
    offsets[r] = static_cast<int>(total);
    total += sizes[r];
  }
  if (total > 250000000LL) throw std::runtime_error("MPI: more than 2 GB gathered");
  std::vector<double> all(static_cast<std::size_t>(total));
  check(MPI_Allgatherv(mine.data(), n, MPI_DOUBLE, all.data(), sizes.data(), offsets.data(), MPI_DOUBLE, MPI_COMM_WORLD), "MPI_Allgatherv");
  return all;
#else
  return mine;
#endif
}

void barrier() {
#ifdef PHOTOCHARGE_HAVE_MPI
  if (g_size > 1) check(MPI_Barrier(MPI_COMM_WORLD), "MPI_Barrier");
#endif
}

}  // namespace photocharge::services::mpi
