// Thread count of the NN kernels (Eigen's GEMM, parallelised with OpenMP).
#pragma once

#include <functional>

namespace locus::nn {
// Sets the number of threads the matrix products may use (>= 1). Process-wide.
void SetNumThreads(int threads);
// The configured thread count, or 1 inside a parallel region (no nested parallelism).
int NumThreads();

// Runs `a` and `b`, concurrently on two threads when NumThreads() >= 2 (each then runs its
// matrix products on one thread), else one after the other. For independent networks, such as
// the actor and the critic, this scales far better than splitting each product in two.
template <typename A, typename B>
void RunConcurrently(A&& a, B&& b);
template <typename A, typename B>
void RunConcurrently(A&& a, B&& b) {
  if (NumThreads() < 2) {
    a();
    b();
    return;
  }
#pragma omp parallel sections num_threads(2)
  {
#pragma omp section
    a();
#pragma omp section
    b();
  }
}

// Runs body(0, count / 2) and body(count / 2, count) the way RunConcurrently runs two tasks
// (the shape of env::VectorEnv::ParallelFor, so that it can be passed as one).
inline void RunHalves(int count, const std::function<void(int, int)>& body) {
  const int mid = count / 2;
  RunConcurrently([&] { body(0, mid); }, [&] { body(mid, count); });
}

}  // namespace locus::nn
