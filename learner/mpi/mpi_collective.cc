#include "learner/mpi/mpi_collective.h"

#include <mpi.h>

#include <cstdlib>
#include <limits>

#include <fmt/format.h>

#include "common/check.h"

namespace locus::learner {
namespace {

int Count(size_t n) {
  LOCUS_CHECK_MSG(n <= static_cast<size_t>(std::numeric_limits<int>::max()),
                  "an MPI message of more than 2^31 elements");
  return static_cast<int>(n);
}

template <typename T>
MPI_Datatype TypeOf();
template <>
MPI_Datatype TypeOf<float>() {
  return MPI_FLOAT;
}
template <>
MPI_Datatype TypeOf<double>() {
  return MPI_DOUBLE;
}

// Reduce to rank 0, then broadcast: the same bits on every rank.
template <typename T>
void SumOnEveryRank(std::span<T> values, int rank) {
  if (values.empty()) return;
  const int n = Count(values.size());
  if (rank == 0)
    MPI_Reduce(MPI_IN_PLACE, values.data(), n, TypeOf<T>(), MPI_SUM, 0, MPI_COMM_WORLD);
  else
    MPI_Reduce(values.data(), nullptr, n, TypeOf<T>(), MPI_SUM, 0, MPI_COMM_WORLD);
  MPI_Bcast(values.data(), n, TypeOf<T>(), 0, MPI_COMM_WORLD);
}

}  // namespace

StatusOr<std::unique_ptr<MpiCollective>> MpiCollective::Create(int* argc, char*** argv) {
  int initialized = 0;
  MPI_Initialized(&initialized);
  if (!initialized && MPI_Init(argc, argv) != MPI_SUCCESS)  // (null, null) is valid
    return Internal("MPI_Init failed: the learner ranks cannot start");
  int rank = 0, size = 1;
  MPI_Comm_rank(MPI_COMM_WORLD, &rank);
  MPI_Comm_size(MPI_COMM_WORLD, &size);
  return std::unique_ptr<MpiCollective>(new MpiCollective(rank, size));
}

MpiCollective::~MpiCollective() {
  int finalized = 0;
  MPI_Finalized(&finalized);
  if (!finalized) MPI_Finalize();
}

void MpiCollective::Sum(std::span<float> values) { SumOnEveryRank(values, rank_); }
void MpiCollective::Sum(std::span<double> values) { SumOnEveryRank(values, rank_); }

void MpiCollective::Broadcast(std::span<float> values, int root) {
  if (values.empty()) return;
  MPI_Bcast(values.data(), Count(values.size()), MPI_FLOAT, root, MPI_COMM_WORLD);
}

std::vector<int64_t> MpiCollective::AllGather(int64_t value) {
  std::vector<int64_t> all(static_cast<size_t>(size_));
  static_assert(sizeof(int64_t) == sizeof(long long));
  long long mine = value;
  MPI_Allgather(&mine, 1, MPI_LONG_LONG, all.data(), 1, MPI_LONG_LONG, MPI_COMM_WORLD);
  return all;
}

void MpiCollective::AllReduceSum(std::span<float> values) {
  if (values.empty()) return;
  MPI_Allreduce(MPI_IN_PLACE, values.data(), Count(values.size()), MPI_FLOAT, MPI_SUM,
                MPI_COMM_WORLD);
}

void MpiCollective::Abort(int code) {
  MPI_Abort(MPI_COMM_WORLD, code);
  std::abort();  // MPI_Abort does not return
}

std::string MpiCollective::Describe() const {
  char version[MPI_MAX_LIBRARY_VERSION_STRING];
  int length = 0;
  MPI_Get_library_version(version, &length);
  std::string lib(version, static_cast<size_t>(length));
  if (const size_t comma = lib.find(','); comma != std::string::npos) lib.resize(comma);
  return fmt::format("MPI ({}), {} rank{}", lib, size_, size_ == 1 ? "" : "s");
}

}  // namespace locus::learner
