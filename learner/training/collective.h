// The learner ranks of a data-parallel run (`mpirun -np R locus-learner ...`): what the PPO
// update needs to average gradients and statistics over them. One rank (SoloCollective) is the
// default and changes nothing; learner/mpi_collective.h runs R ranks over MPI (LOCUS_MPI).
//
// Every call is collective: each rank makes the same calls in the same order, with spans of the
// same size. Every rank ends with bit-identical results (so the ranks' weights never drift).
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <vector>

namespace locus::learner {

class Collective {
 public:
  virtual ~Collective() = default;
  virtual int rank() const = 0;
  virtual int size() const = 0;
  // Element-wise sums over the ranks, in place.
  virtual void Sum(std::span<float> values) = 0;
  virtual void Sum(std::span<double> values) = 0;
  // Rank `root`'s values on every rank, in place.
  virtual void Broadcast(std::span<float> values, int root) = 0;
  // Every rank's `value`, in rank order.
  virtual std::vector<int64_t> AllGather(int64_t value) = 0;
  // What this collective runs on, for the log ("solo", "MPI (Open MPI 4.1.4), 2 ranks").
  virtual std::string Describe() const = 0;
};

// One rank: sums and broadcasts are the identity.
class SoloCollective final : public Collective {
 public:
  int rank() const override { return 0; }
  int size() const override { return 1; }
  void Sum(std::span<float>) override {}
  void Sum(std::span<double>) override {}
  void Broadcast(std::span<float>, int) override {}
  std::vector<int64_t> AllGather(int64_t value) override { return {value}; }
  std::string Describe() const override { return "solo"; }
};

// True when this process was started by an MPI launcher (mpirun, srun with PMIx): its
// environment names a world size. (Built with or without MPI, so that a build without it can
// refuse to run as ranks.)
bool LaunchedByMpi();

// A 64-bit FNV-1a hash of `values`' bytes: the ranks compare it to check they hold the same
// weights.
uint64_t HashFloats(std::span<const float> values);

}  // namespace locus::learner
