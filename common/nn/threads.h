// Thread count of the NN kernels (Eigen's GEMM, parallelised with OpenMP).
#pragma once

namespace locus::nn {
// Sets the number of threads the matrix products may use (>= 1). Process-wide.
void SetNumThreads(int threads);
int NumThreads();
}  // namespace locus::nn
