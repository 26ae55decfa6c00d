// The learner ranks over MPI (Open MPI 4.1 as packaged): `mpirun -np R locus-learner ...` or
// `srun`. Sums reduce to rank 0 and broadcast the result, so every rank gets the very same bits
// whatever algorithm the MPI library picks (an all-reduce may add in a different order on each
// rank); the cost is two messages instead of one (`locus-bench allreduce` measures both).
#pragma once

#include <memory>

#include "common/status.h"
#include "learner/training/collective.h"

namespace locus::learner {

class MpiCollective final : public Collective {
 public:
  // Initialises MPI (once per process) and joins MPI_COMM_WORLD.
  static StatusOr<std::unique_ptr<MpiCollective>> Create(int* argc, char*** argv);
  ~MpiCollective() override;  // finalises MPI

  int rank() const override { return rank_; }
  int size() const override { return size_; }
  void Sum(std::span<float> values) override;
  void Sum(std::span<double> values) override;
  void Broadcast(std::span<float> values, int root) override;
  std::vector<int64_t> AllGather(int64_t value) override;
  std::string Describe() const override;

  // The MPI library's own all-reduce (whose results may differ in the last bits between ranks),
  // for `locus-bench allreduce`.
  void AllReduceSum(std::span<float> values);
  // Ends every rank's process (MPI_Abort): a rank that fails alone must not leave the others
  // waiting in a collective.
  [[noreturn]] void Abort(int code);

 private:
  MpiCollective(int rank, int size) : rank_(rank), size_(size) {}
  int rank_, size_;
};

}  // namespace locus::learner
