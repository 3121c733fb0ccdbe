#pragma once
// MPI for the command line (Open MPI; optional at build time: without PHOTOCHARGE_HAVE_MPI every
// function is the one-process case). MPI is initialised only when the process was started by
// mpirun / srun (their environment variables), so the plain binary behaves as before.
#include <cstdint>
#include <string>
#include <vector>

namespace photocharge::services::mpi {

/// Initialises MPI when started under mpirun or srun; call once in main, after the signal set-up.
void init(int* argc, char*** argv);
/// MPI_Finalize when initialised.
void finalize();
/// Ends every rank of the job (MPI_Abort) with this exit status; only when size() > 1.
[[noreturn]] void abort_job(int code);
bool built_with_mpi();
int rank();
int size();
/// Element-wise sums over the ranks, in place on every rank (MPI_Allreduce).
void sum(std::vector<double>& v);
void sum(std::vector<int64_t>& v);
/// The largest value over the ranks.
long long max(long long v);
/// Rank 0 receives every rank's string (index = rank); the others get an empty vector.
std::vector<std::string> gather(const std::string& mine);
/// Every rank's vector, concatenated in rank order, on every rank (MPI_Allgatherv).
std::vector<double> gather_all(const std::vector<double>& mine);
/// Every rank waits for the others.
void barrier();

}  // namespace photocharge::services::mpi
