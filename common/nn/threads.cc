#include "common/nn/threads.h"

#include <omp.h>

#include <Eigen/Core>

#include "common/check.h"

namespace locus::nn {
void SetNumThreads(int threads) {
  LOCUS_CHECK(threads >= 1);
  Eigen::setNbThreads(threads);
}
int NumThreads() { return omp_in_parallel() ? 1 : Eigen::nbThreads(); }
}  // namespace locus::nn
