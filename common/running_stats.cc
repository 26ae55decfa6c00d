#include "common/running_stats.h"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>

namespace locus {

void RunningMeanStd::Update(const float* x, int64_t n) {
  if (n <= 0) return;
  double sum = 0.0;
  for (int64_t i = 0; i < n; ++i) sum += x[i];
  const double batch_mean = sum / n;
  double sq = 0.0;
  for (int64_t i = 0; i < n; ++i) sq += (x[i] - batch_mean) * (x[i] - batch_mean);
  UpdateMoments(static_cast<double>(n), batch_mean, sq / n);
}

void RunningMeanStd::UpdateMoments(double n, double batch_mean, double batch_var) {
  if (n <= 0) return;
  if (count_ == 0.0) {
    mean_ = batch_mean;
    var_ = batch_var;
    count_ = n;
    return;
  }
  const double total = count_ + n;
  const double delta = batch_mean - mean_;
  mean_ += delta * n / total;
  var_ = (var_ * count_ + batch_var * n + delta * delta * count_ * n / total) / total;
  count_ = total;
}

double RunningMeanStd::stddev() const { return std::max(std::sqrt(var_), 1e-4); }

model::RunningStatsState RunningMeanStd::ToProto() const {
  model::RunningStatsState s;
  s.set_mean(mean_);
  s.set_var(var_);
  s.set_count(count_);
  return s;
}

Status RunningMeanStd::FromProto(const model::RunningStatsState& state) {
  if (!std::isfinite(state.mean()) || !std::isfinite(state.var()) || state.var() < 0.0 ||
      !std::isfinite(state.count()) || state.count() < 0.0)
    return InvalidArgument(
        fmt::format("value normaliser state (mean {}, var {}, count {}) is invalid", state.mean(),
                    state.var(), state.count()));
  mean_ = state.mean();
  var_ = state.var();
  count_ = state.count();
  return Status::Ok();
}

}  // namespace locus
