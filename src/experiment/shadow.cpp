#include "mepnav/experiment/shadow.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <string>

#include "mepnav/error.hpp"

namespace mepnav::experiment {

namespace {
// Average ranks (0-based) of the values, ties sharing the mean of their positions.
Eigen::ArrayXd ranks(const Eigen::ArrayXf& a) {
  const Eigen::Index n = a.size();
  std::vector<Eigen::Index> order(static_cast<std::size_t>(n));
  std::iota(order.begin(), order.end(), Eigen::Index(0));
  std::sort(order.begin(), order.end(), [&](Eigen::Index i, Eigen::Index j) { return a[i] < a[j]; });
  Eigen::ArrayXd r(n);
  for (Eigen::Index k = 0; k < n;) {
    Eigen::Index end = k + 1;
    while (end < n && a[order[std::size_t(end)]] == a[order[std::size_t(k)]]) ++end;
    const double mean_rank = 0.5 * double(k + end - 1);
    for (Eigen::Index m = k; m < end; ++m) r[order[std::size_t(m)]] = mean_rank;
    k = end;
  }
  return r;
}
}  // namespace

double rank_correlation(const Eigen::ArrayXf& a, const Eigen::ArrayXf& b) {
  if (a.size() != b.size() || a.size() < 2) return 0.0;
  const Eigen::ArrayXd ra = ranks(a), rb = ranks(b);
  const Eigen::ArrayXd da = ra - ra.mean(), db = rb - rb.mean();
  const double saa = (da * da).sum(), sbb = (db * db).sum();
  if (saa <= 0 || sbb <= 0) return 0.0;
  return (da * db).sum() / std::sqrt(saa * sbb);
}

ShadowedPredictor::ShadowedPredictor(std::unique_ptr<ErrorPredictor> inner, const Config& config)
    : inner_(std::move(inner)), oracle_(config) {
  if (!inner_) throw Error("ShadowedPredictor needs a predictor to wrap (got null)");
}

void ShadowedPredictor::attach(const sim::SimRobot* robot, std::function<double()> clock) {
  oracle_.attach(robot);
  clock_ = std::move(clock);
}

void ShadowedPredictor::predict(const Eigen::ArrayXXf& v, const Eigen::ArrayXXf& omega, Eigen::ArrayXf& tau) {
  inner_->predict(v, omega, tau);
  oracle_.predict(v, omega, oracle_tau_);
  const Eigen::Index n = tau.size();
  if (n == 0 || oracle_tau_.size() != n || !tau.allFinite() || !oracle_tau_.allFinite()) return;
  OracleAgreement a;
  a.t = clock_ ? clock_() : 0.0;
  a.rank_correlation = rank_correlation(tau, oracle_tau_);
  scratch_.resize(static_cast<std::size_t>(n));
  for (Eigen::Index i = 0; i < n; ++i) scratch_[std::size_t(i)] = std::fabs(tau[i] - oracle_tau_[i]);
  std::nth_element(scratch_.begin(), scratch_.begin() + n / 2, scratch_.end());
  a.median_abs_error = scratch_[std::size_t(n / 2)];
  Eigen::Index fav = 0;
  tau.minCoeff(&fav);
  a.favourite_tau = tau[fav];
  a.favourite_oracle_tau = oracle_tau_[fav];
  a.best_oracle_tau = oracle_tau_.minCoeff();
  records_.push_back(a);
}

}  // namespace mepnav::experiment
