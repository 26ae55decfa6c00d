// A running mean and variance (the value normaliser's statistics, SPEC section 3), with its
// checkpoint form.
#pragma once

#include <cstdint>

#include "common/proto/model.pb.h"
#include "common/status.h"

namespace locus {

// Running mean and variance over every value seen (Chan et al.'s parallel update), in double.
class RunningMeanStd {
 public:
  void Update(const float* x, int64_t n);
  // The same from a batch's size, mean and population variance (the data-parallel learner
  // computes them over every rank's values).
  void UpdateMoments(double n, double batch_mean, double batch_var);
  double mean() const { return mean_; }
  double var() const { return var_; }
  double stddev() const;  // sqrt(var), at least 1e-4 (so targets never blow up)
  double count() const { return count_; }
  model::RunningStatsState ToProto() const;
  Status FromProto(const model::RunningStatsState& state);

 private:
  double mean_ = 0.0, var_ = 1.0, count_ = 0.0;
};

}  // namespace locus
