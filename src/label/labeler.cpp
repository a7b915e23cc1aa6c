#include "mepnav/label/labeler.hpp"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <numeric>
#include <ostream>
#include <system_error>

#if defined(__linux__)
#include <sys/mman.h>
#endif

#include "mepnav/error.hpp"
#include "mepnav/io/csv.hpp"
#include "mepnav/io/atomic_file.hpp"
#include "mepnav/model/angles.hpp"
#include "mepnav/model/held_command.hpp"

namespace mepnav {

namespace fs = std::filesystem;

DropCounts& DropCounts::operator+=(const DropCounts& o) {
  in_gap += o.in_gap;
  history_before_segment_start += o.history_before_segment_start;
  horizon_past_segment_end += o.horizon_past_segment_end;
  no_image += o.no_image;
  no_history_image += o.no_history_image;
  counterfactual_without_sample += o.counterfactual_without_sample;
  return *this;
}

namespace {

/// Maps the whole pages inside [data, data + bytes) writable now, in one system call, instead of one
/// page fault per 4 KiB page at the first write (MADV_POPULATE_WRITE, Linux 5.14; the contents are
/// unchanged). A hint: ignored where unavailable or when it fails.
void prefault(const void* data, std::size_t bytes) {
#if defined(__linux__) && defined(MADV_POPULATE_WRITE)
  constexpr std::uintptr_t kPage = 4096;
  const auto begin = (reinterpret_cast<std::uintptr_t>(data) + kPage - 1) & ~(kPage - 1);
  const auto end = (reinterpret_cast<std::uintptr_t>(data) + bytes) & ~(kPage - 1);
  if (end > begin) (void)::madvise(reinterpret_cast<void*>(begin), end - begin, MADV_POPULATE_WRITE);
#else
  (void)data;
  (void)bytes;
#endif
}

template <typename T>
void prefault_capacity(const std::vector<T>& v) {
  prefault(v.data(), v.capacity() * sizeof(T));
}

/// prefault_capacity of every per-sample array of s (after reserve: what label() will write).
void prefault_capacities(const LabeledSamples& s) {
  for (const auto* a : {&s.t, &s.tau, &s.x0, &s.y0, &s.yaw0, &s.deviations}) prefault_capacity(*a);
  prefault_capacity(s.grid_index);
  prefault_capacity(s.segment);
  prefault_capacity(s.images);
  prefault_capacity(s.counterfactual);
}

}  // namespace

void LabeledSamples::reserve(std::size_t n, std::size_t counterfactual_rows_wanted) {
  const auto h = static_cast<std::size_t>(horizon), f = static_cast<std::size_t>(frames);
  for (auto* a : {&t, &tau, &x0, &y0, &yaw0}) a->reserve(n);
  deviations.reserve(n * h);
  grid_index.reserve(n);
  segment.reserve(n);
  images.reserve(n * f);
  counterfactual.reserve(n);
  counterfactual_rows.reserve(counterfactual_rows_wanted);
  counterfactual_v.reserve(counterfactual_rows_wanted * h);
  counterfactual_omega.reserve(counterfactual_rows_wanted * h);
}

namespace {

/// The prefix sums of label()'s windows without lags, Phi_m (0 at each segment's first grid time
/// and in gaps), with cos Phi_m and sin Phi_m, for the grid times m = next - R .. next - 1 in a ring
/// of R >= H + 1 entries (R a power of two). They are computed in grid order on demand: the windows
/// read m = k .. k + H with k increasing, so each is computed once, and nothing per grid time is
/// stored (three arrays of the run's length were first-touched memory on every call).
class HeadingPrefixRing {
 public:
  HeadingPrefixRing(const ResampledRun& grid, const std::vector<std::ptrdiff_t>& segment_first, double dt,
                    double yaw_rate_gain, int horizon)
      : grid_(grid), segment_first_(segment_first), dt_(dt), yaw_rate_gain_(yaw_rate_gain) {
    std::size_t size = 1;
    while (size < static_cast<std::size_t>(horizon) + 1) size *= 2;
    mask_ = size - 1;
    phi_.resize(size);
    cos_.resize(size);
    sin_.resize(size);
  }
  /// Computes the entries up to grid time last (inclusive); last must not decrease between calls.
  void extend_to(std::ptrdiff_t last) {
    for (; next_ <= last; ++next_) {
      const int s = grid_.segment[static_cast<std::size_t>(next_)];
      double phi = 0.0, c = 1.0, sn = 0.0;
      if (s >= 0) {
        phi = next_ == segment_first_[static_cast<std::size_t>(s)]
                  ? 0.0
                  : previous_ + dt_ * (yaw_rate_gain_ * grid_.omega(next_ - 1));
        c = std::cos(phi);
        sn = std::sin(phi);
      }
      const std::size_t r = static_cast<std::size_t>(next_) & mask_;
      phi_[r] = phi;
      cos_[r] = c;
      sin_[r] = sn;
      previous_ = phi;
    }
  }
  double phi(std::ptrdiff_t m) const { return phi_[static_cast<std::size_t>(m) & mask_]; }
  double cos_phi(std::ptrdiff_t m) const { return cos_[static_cast<std::size_t>(m) & mask_]; }
  double sin_phi(std::ptrdiff_t m) const { return sin_[static_cast<std::size_t>(m) & mask_]; }

 private:
  const ResampledRun& grid_;
  const std::vector<std::ptrdiff_t>& segment_first_;
  double dt_, yaw_rate_gain_;
  std::size_t mask_ = 0;
  std::vector<double> phi_, cos_, sin_;
  std::ptrdiff_t next_ = 0;  ///< first grid time not computed yet
  double previous_ = 0.0;    ///< Phi of grid time next_ - 1
};

/// Sample s's actions in the layout of LabeledSamples: the grid's from its grid index, or its
/// counterfactual row's.
const double* action_window(const LabeledRun& run, std::size_t s, const Eigen::ArrayXd& grid_values,
                            const std::vector<double>& counterfactual_values) {
  const LabeledSamples& samples = run.samples;
  if (!samples.counterfactual[s]) return grid_values.data() + samples.grid_index[s];
  const auto& rows = samples.counterfactual_rows;
  const auto c = static_cast<std::size_t>(std::lower_bound(rows.begin(), rows.end(), s) - rows.begin());
  return counterfactual_values.data() + c * static_cast<std::size_t>(samples.horizon);
}

}  // namespace

void PackedStrings::assign(const std::vector<std::string>& strings) {
  std::size_t total = 0;
  for (const std::string& s : strings) total += s.size();
  chars.clear();
  chars.reserve(total);
  ends.clear();
  ends.reserve(strings.size());
  prefault(chars.data(), chars.capacity());
  prefault_capacity(ends);
  for (const std::string& s : strings) {
    chars += s;
    ends.push_back(chars.size());
  }
}

const double* LabeledRun::v_window(std::size_t s) const {
  return action_window(*this, s, grid.v, samples.counterfactual_v);
}

const double* LabeledRun::omega_window(std::size_t s) const {
  return action_window(*this, s, grid.omega, samples.counterfactual_omega);
}

std::size_t LabeledSamples::counterfactual_count() const {
  return static_cast<std::size_t>(std::count(counterfactual.begin(), counterfactual.end(), std::uint8_t{1}));
}

namespace {

// Grid times are computed as t_start + k dt, so comparisons against stream timestamps and the image
// tolerance allow for rounding of that sum (a nanosecond is far below any clock resolution we see).
constexpr double kTimeSlack = 1e-9;

/// Walks a sorted timestamp array alongside increasing query times. After advance(q):
/// t[i] <= q < t[i+1] (i is clamped to [0, n-2] for n >= 2, so a query before t[0] or after t[n-1]
/// extrapolates nothing: callers clamp), and `crossed_gap` is set if some interval with a gap
/// larger than max_gap was stepped over since the last reset.
class StreamCursor {
 public:
  StreamCursor(const std::vector<double>& t, double max_gap) : t_(t), max_gap_(max_gap) {}
  void advance(double q) {
    while (i_ + 1 < t_.size() && t_[i_ + 1] <= q) {
      if (t_[i_ + 1] - t_[i_] > max_gap_) crossed_gap_ = true;
      ++i_;
    }
  }
  std::size_t index() const { return i_; }
  /// q lies strictly inside an interval longer than max_gap.
  bool in_gap(double q) const {
    return i_ + 1 < t_.size() && q > t_[i_] && t_[i_ + 1] - t_[i_] > max_gap_;
  }
  bool take_crossed_gap() {
    const bool c = crossed_gap_;
    crossed_gap_ = false;
    return c;
  }
  /// Linear interpolation of values at q (clamped to the end values outside [t[0], t[n-1]]).
  double linear(const std::vector<double>& values, double q) const {
    if (q <= t_[i_] || i_ + 1 >= t_.size()) return values[i_];
    const double t0 = t_[i_], t1 = t_[i_ + 1];
    if (q >= t1) return values[i_ + 1];
    const double a = (q - t0) / (t1 - t0);
    return values[i_] + a * (values[i_ + 1] - values[i_]);
  }
  /// Index of the sample nearest to q, or -1 when it is further than tolerance.
  int nearest(double q, double tolerance) const {
    std::size_t best = i_;
    double d = std::abs(t_[i_] - q);
    if (i_ + 1 < t_.size()) {
      const double d1 = std::abs(t_[i_ + 1] - q);
      if (d1 < d) {
        best = i_ + 1;
        d = d1;
      }
    }
    return d <= tolerance + kTimeSlack ? static_cast<int>(best) : -1;
  }

 private:
  const std::vector<double>& t_;
  double max_gap_;
  std::size_t i_ = 0;
  bool crossed_gap_ = false;
};

std::string range_text(const std::vector<double>& t, double shift = 0.0) {
  return "[" + io::format_double(t.front() + shift) + ", " + io::format_double(t.back() + shift) + "]";
}

bool csv_safe(const std::string& s) { return s.find_first_of(",\"\n\r") == std::string::npos; }

}  // namespace

ResampledRun resample_run(const RunLog& log, const ModelOptions& model, const LabelOptions& label) {
  validate_run_log(log);
  const auto& odo = log.odometry;
  const auto& cmd = log.commands;
  const auto& img = log.images;
  const double d = model.delay;

  ResampledRun g;
  g.dt = model.dt;
  g.t_start = std::max({odo.t.front(), cmd.t.front() + d, img.t.front()});
  g.t_end = std::min({odo.t.back(), cmd.t.back() + d, img.t.back()});
  if (g.t_end < g.t_start) {
    throw Error({log.dir.string()}, "the streams do not overlap in time: odometry " + range_text(odo.t) +
                                        ", commands (+ delay " + io::format_double(d) + " s) " + range_text(cmd.t, d) +
                                        ", images " + range_text(img.t));
  }
  const double steps = std::floor((g.t_end - g.t_start) / g.dt + kTimeSlack) + 1;
  if (!(steps <= kMaxGridTimes)) {  // read_run_log limits the span; logs built in memory may not
    throw Error({log.dir.string(), 0, 0, "model.dt"},
                "the streams overlap for " + io::format_double(g.t_end - g.t_start) + " s, a grid of " +
                    io::format_double(steps) + " times at dt " + io::format_double(g.dt) + " s; the limit is " +
                    io::format_double(kMaxGridTimes) + " (are the timestamps in seconds?)");
  }
  const auto n = static_cast<Eigen::Index>(steps);
  g.t.resize(n);
  g.x.resize(n);
  g.y.resize(n);
  g.yaw.resize(n);
  g.v.resize(n);
  g.omega.resize(n);
  for (const auto* a : {&g.t, &g.x, &g.y, &g.yaw, &g.v, &g.omega})
    prefault(a->data(), static_cast<std::size_t>(a->size()) * sizeof(double));
  for (auto* a : {&g.image, &g.segment}) {
    a->reserve(static_cast<std::size_t>(n));
    prefault_capacity(*a);
    a->assign(static_cast<std::size_t>(n), -1);
  }

  // Realized states: the one odometry resampler (yaw unwrapped along the stream, interpolated,
  // wrapped), driven by this loop's cursor.
  const OdometryInterpolator odometry(odo);

  StreamCursor co(odo.t, label.max_gap), cc(cmd.t, label.max_gap), ci(img.t, label.max_gap);
  const bool hold = label.command_interpolation == CommandInterpolation::kHold;
  int segment = -1;
  bool previous_valid = false;
  for (Eigen::Index k = 0; k < n; ++k) {
    const double t = g.t_start + static_cast<double>(k) * g.dt;
    const double tc = t - d;  // the command acting at t was sent at t - delay
    g.t(k) = t;
    co.advance(t);
    cc.advance(tc);
    ci.advance(t);
    const Eigen::Vector3d pose = odometry.pose(t, co.index());
    g.x(k) = pose(0);
    g.y(k) = pose(1);
    g.yaw(k) = pose(2);
    if (hold) {
      // The held signal averaged over the step the command acts on (model/held_command.hpp): what
      // a robot applying it continuously sees. Commands on the grid (simulated runs) give exactly
      // the sample at tc, as before.
      average_held_command(cmd.t, cmd.v, cmd.omega, tc, g.dt, kTimeSlack, g.v(k), g.omega(k));
    } else {
      g.v(k) = cc.linear(cmd.v, tc);
      g.omega(k) = cc.linear(cmd.omega, tc);
    }
    g.image[static_cast<std::size_t>(k)] = ci.nearest(t, label.image_tolerance);

    const bool crossed = co.take_crossed_gap() | cc.take_crossed_gap() | ci.take_crossed_gap();
    const bool valid = !(co.in_gap(t) || cc.in_gap(tc) || ci.in_gap(t));
    if (valid) {
      if (!previous_valid || crossed) ++segment;
      g.segment[static_cast<std::size_t>(k)] = segment;
    }
    previous_valid = valid;
  }
  g.segments = segment + 1;
  return g;
}

ModelErrorLabeler::ModelErrorLabeler(const ModelOptions& model, const LabelOptions& label)
    : model_options_(model), label_(label), norm_(StateErrorNorm::from(label)), model_(model) {
  auto problems = check(model);
  const auto label_problems = check(label);
  problems.insert(problems.end(), label_problems.begin(), label_problems.end());
  if (!problems.empty()) {
    throw Error(SourceLocation{"", 0, 0, problems.front().first}, problems.front().second);
  }
}

double ModelErrorLabeler::state_error(double dx, double dy, double dyaw) const {
  return mepnav::state_error(dx, dy, dyaw, norm_);
}

LabeledRun ModelErrorLabeler::label(const RunLog& log, const std::string& name) const {
  LabeledRun run;
  run.name = name.empty() ? log.dir.string() : name;
  run.dir = log.dir;
  run.image_files.assign(log.images.file);
  run.log_drops = log.drops;
  run.time = log.time;
  run.grid = resample_run(log, model_options_, label_);
  const ResampledRun& g = run.grid;

  const int horizon = label_.horizon;
  const int frames = label_.history_frames;
  const int spacing = label_.history_spacing;
  const auto history = static_cast<std::ptrdiff_t>(frames - 1) * spacing;  // m n grid steps back
  const auto n = static_cast<std::ptrdiff_t>(g.size());

  LabeledSamples& out = run.samples;
  out.horizon = horizon;
  out.frames = frames;

  // First and last grid index of each segment.
  std::vector<std::ptrdiff_t> seg_first(static_cast<std::size_t>(g.segments), -1), seg_last(static_cast<std::size_t>(g.segments), -1);
  for (std::ptrdiff_t k = 0; k < n; ++k) {
    const int s = g.segment[static_cast<std::size_t>(k)];
    if (s < 0) continue;
    if (seg_first[static_cast<std::size_t>(s)] < 0) seg_first[static_cast<std::size_t>(s)] = k;
    seg_last[static_cast<std::size_t>(s)] = k;
  }

  DubinsModeld::Controls u(horizon, 2);
  DubinsModeld::States states(horizon + 1, 3), realized(horizon + 1, 3);
  Eigen::VectorXd deviations(horizon);
  const std::size_t reserve = static_cast<std::size_t>(std::max<std::ptrdiff_t>(0, n - horizon - history));
  out.reserve(reserve);
  prefault_capacities(out);

  // Without lags (the default) every window's canonical heading is its start yaw plus a difference
  // of one prefix sum along the segment: yaw_{k,j} = yaw_k + (Phi_{k+j} - Phi_k), Phi_m = sum over
  // the segment's steps i < m of dt yaw_rate_gain omega_i (Eq. 7). So cos and sin of every heading
  // follow by angle addition from cos/sin of Phi, computed once per grid time (HeadingPrefixRing),
  // and one sincos of alpha_k = yaw_k - Phi_k per window, instead of a cos and a sin per step of
  // every window (the trig was almost all of the labeling time: docs/performance.md, "Labeling").
  // The states agree with DubinsModel::rollout to rounding (a few 1e-16 times the size of Phi;
  // tested to 1e-9 on an hour-long winding run); with lags the rates depend on where the window
  // starts, so rollout() runs per window as before.
  const bool windows_share_headings = !(model_.lag_v > 0.0) && !(model_.lag_omega > 0.0);
  HeadingPrefixRing prefix(g, seg_first, model_.dt, model_.yaw_rate_gain, horizon);
  const double step_scale = model_.dt * model_.speed_gain;

  for (std::ptrdiff_t k = 0; k < n; ++k) {
    const int s = g.segment[static_cast<std::size_t>(k)];
    if (s < 0) {
      ++run.dropped.in_gap;
      continue;
    }
    if (k - history < seg_first[static_cast<std::size_t>(s)]) {
      ++run.dropped.history_before_segment_start;
      continue;
    }
    if (k + horizon > seg_last[static_cast<std::size_t>(s)]) {
      ++run.dropped.horizon_past_segment_end;
      continue;
    }
    if (g.image[static_cast<std::size_t>(k)] < 0) {
      ++run.dropped.no_image;
      continue;
    }
    bool history_ok = true;
    for (int f = 1; f < frames; ++f) history_ok &= g.image[static_cast<std::size_t>(k - f * spacing)] >= 0;
    if (!history_ok) {
      ++run.dropped.no_history_image;
      continue;
    }

    // Eq. 1: canonical rollout from the realized state xhat_k with the actions u_k .. u_{k+H-1}.
    double tau = 0.0;
    if (windows_share_headings) {
      prefix.extend_to(k + horizon);
      const double alpha = g.yaw(k) - prefix.phi(k);
      const double cos_alpha = std::cos(alpha), sin_alpha = std::sin(alpha);
      double x = g.x(k), y = g.y(k);
      for (int j = 0; j < horizon; ++j) {
        const std::ptrdiff_t m = k + j;
        // Eq. 7's Euler step uses the heading before the step, yaw_{k,j}.
        const double cos_yaw = cos_alpha * prefix.cos_phi(m) - sin_alpha * prefix.sin_phi(m);
        const double sin_yaw = sin_alpha * prefix.cos_phi(m) + cos_alpha * prefix.sin_phi(m);
        const double step = step_scale * g.v(k + j);
        x += step * cos_yaw;
        y += step * sin_yaw;
        const double yaw = alpha + prefix.phi(m + 1);
        const double e = mepnav::state_error(x - g.x(k + j + 1), y - g.y(k + j + 1), yaw - g.yaw(k + j + 1), norm_);
        deviations(j) = e;
        if (tau < e) tau = e;
      }
    } else {
      u.col(0) = g.v.segment(k, horizon).matrix();
      u.col(1) = g.omega.segment(k, horizon).matrix();
      const Eigen::Vector3d x0(g.x(k), g.y(k), g.yaw(k));
      model_.rollout(x0, u, states);
      realized.col(0) = g.x.segment(k, horizon + 1).matrix();
      realized.col(1) = g.y.segment(k, horizon + 1).matrix();
      realized.col(2) = g.yaw.segment(k, horizon + 1).matrix();
      tau = trajectory_deviations(states, realized, norm_, deviations);
    }

    out.grid_index.push_back(static_cast<std::size_t>(k));
    out.segment.push_back(s);
    out.t.push_back(g.t(k));
    out.tau.push_back(tau);
    out.deviations.insert(out.deviations.end(), deviations.data(), deviations.data() + horizon);
    out.counterfactual.push_back(0);
    out.x0.push_back(g.x(k));
    out.y0.push_back(g.y(k));
    out.yaw0.push_back(g.yaw(k));
    for (int f = 0; f < frames; ++f) out.images.push_back(g.image[static_cast<std::size_t>(k - f * spacing)]);
  }

  if (!log.dir.empty()) {
    const fs::path file = log.dir / "counterfactuals.csv";
    std::error_code ec;
    if (fs::is_regular_file(file, ec)) add_counterfactuals(run, read_counterfactuals(file, horizon), file.string());
  }
  return run;
}

void ModelErrorLabeler::add_counterfactuals(LabeledRun& run, const CounterfactualTable& table,
                                            const std::string& file) const {
  // A counterfactual's t is the simulator's clock (steps dt + reset gaps), the grid's t_start + k dt:
  // the same instants computed two ways, so they are matched with a tolerance far below dt.
  constexpr double kGridMatch = 1e-6;
  LabeledSamples& in = run.samples;
  const std::size_t h = static_cast<std::size_t>(label_.horizon);
  if (table.size() == 0) return;
  if (table.horizon != label_.horizon) {
    throw Error({file, 1, 0, "v_0"}, "counterfactual sequences of " + std::to_string(table.horizon) +
                                         " actions, but label.horizon is " + std::to_string(label_.horizon));
  }
  if (in.counterfactual_count() > 0) throw Error({file}, "the run already has counterfactual samples");
  const ResampledRun& g = run.grid;
  const auto n = static_cast<long long>(g.size());
  // rows_of[s]: the table rows attached to executed sample s, in file order.
  std::vector<std::vector<std::size_t>> rows_of(in.size());
  std::size_t attached = 0;
  for (std::size_t r = 0; r < table.size(); ++r) {
    const long long k = n == 0 ? -1 : std::llround((table.t[r] - g.t_start) / g.dt);
    if (k < 0 || k >= n || std::abs(g.t(static_cast<Eigen::Index>(k)) - table.t[r]) > kGridMatch) {
      ++run.dropped.counterfactual_without_sample;
      continue;
    }
    const auto it = std::lower_bound(in.grid_index.begin(), in.grid_index.end(), static_cast<std::size_t>(k));
    if (it == in.grid_index.end() || *it != static_cast<std::size_t>(k)) {
      ++run.dropped.counterfactual_without_sample;
      continue;
    }
    rows_of[static_cast<std::size_t>(it - in.grid_index.begin())].push_back(r);
    ++attached;
  }
  if (attached == 0) return;

  // Rebuild the arrays with each executed sample followed by its counterfactual siblings, so that
  // rows stay sorted by time within the run.
  const std::size_t frames = static_cast<std::size_t>(in.frames);
  LabeledSamples out;
  out.horizon = in.horizon;
  out.frames = in.frames;
  out.reserve(in.size() + attached, attached);
  auto copy_row = [](std::vector<double>& to, const std::vector<double>& from, std::size_t row, std::size_t width) {
    to.insert(to.end(), from.begin() + static_cast<std::ptrdiff_t>(row * width),
              from.begin() + static_cast<std::ptrdiff_t>((row + 1) * width));
  };
  auto push_sibling = [&](std::size_t s, std::uint8_t counterfactual) {
    out.grid_index.push_back(in.grid_index[s]);
    out.segment.push_back(in.segment[s]);
    out.t.push_back(in.t[s]);
    out.x0.push_back(in.x0[s]);
    out.y0.push_back(in.y0[s]);
    out.yaw0.push_back(in.yaw0[s]);
    out.images.insert(out.images.end(), in.images.begin() + static_cast<std::ptrdiff_t>(s * frames),
                      in.images.begin() + static_cast<std::ptrdiff_t>((s + 1) * frames));
    out.counterfactual.push_back(counterfactual);
  };
  for (std::size_t s = 0; s < in.size(); ++s) {
    push_sibling(s, 0);
    out.tau.push_back(in.tau[s]);
    copy_row(out.deviations, in.deviations, s, h);
    for (const std::size_t r : rows_of[s]) {
      out.counterfactual_rows.push_back(out.size());
      push_sibling(s, 1);
      out.tau.push_back(table.tau[r]);
      copy_row(out.counterfactual_v, table.v, r, h);
      copy_row(out.counterfactual_omega, table.omega, r, h);
      copy_row(out.deviations, table.deviations, r, h);
    }
  }
  in = std::move(out);
}

void ModelErrorLabeler::trajectories(const LabeledRun& run, std::size_t s, DubinsModeld::States& canonical,
                                     DubinsModeld::States& realized) const {
  const ResampledRun& g = run.grid;
  const int horizon = run.samples.horizon;
  const auto k = static_cast<Eigen::Index>(run.samples.grid_index.at(s));
  DubinsModeld::Controls u(horizon, 2);
  u.col(0) = g.v.segment(k, horizon).matrix();
  u.col(1) = g.omega.segment(k, horizon).matrix();
  model_.rollout(Eigen::Vector3d(g.x(k), g.y(k), g.yaw(k)), u, canonical);
  realized.resize(horizon + 1, 3);
  for (int j = 0; j <= horizon; ++j) {
    canonical(j, 2) = wrap_angle_fast(canonical(j, 2));
    realized(j, 0) = g.x(k + j);
    realized(j, 1) = g.y(k + j);
    realized(j, 2) = g.yaw(k + j);
  }
}

TauStats tau_stats(std::vector<double> tau) {
  TauStats s;
  s.count = tau.size();
  if (tau.empty()) return s;
  std::sort(tau.begin(), tau.end());
  s.min = tau.front();
  s.max = tau.back();
  s.mean = std::accumulate(tau.begin(), tau.end(), 0.0) / static_cast<double>(tau.size());
  auto percentile = [&](double p) {
    const double pos = p * static_cast<double>(tau.size() - 1);
    const auto lo = static_cast<std::size_t>(std::floor(pos));
    const std::size_t hi = std::min(lo + 1, tau.size() - 1);
    return tau[lo] + (pos - static_cast<double>(lo)) * (tau[hi] - tau[lo]);
  };
  s.p50 = percentile(0.5);
  s.p95 = percentile(0.95);
  return s;
}

namespace {

nlohmann::json to_json(const DropCounts& d) {
  return {{"in_gap", d.in_gap},
          {"history_before_segment_start", d.history_before_segment_start},
          {"horizon_past_segment_end", d.horizon_past_segment_end},
          {"no_image", d.no_image},
          {"no_history_image", d.no_history_image},
          {"total", d.total()},
          {"counterfactual_without_sample", d.counterfactual_without_sample}};
}

nlohmann::json to_json(const RunLogDrops& d) {
  return {{"odometry_duplicate_timestamps", d.odometry_duplicates},
          {"command_duplicate_timestamps", d.command_duplicates},
          {"image_duplicate_timestamps", d.image_duplicates},
          {"total", d.total()}};
}

nlohmann::json to_json(const TauStats& s) {
  if (s.count == 0) return nullptr;
  return {{"min", s.min}, {"mean", s.mean}, {"p50", s.p50}, {"p95", s.p95}, {"max", s.max}};
}

/// Image paths as written in labels.csv: relative to the output directory.
std::vector<std::string> relative_image_paths(const LabeledRun& run, const fs::path& out_abs) {
  std::error_code ec;
  const fs::path run_abs = fs::absolute(run.dir.empty() ? fs::path(".") : run.dir, ec);
  fs::path run_rel = fs::relative(run_abs, out_abs, ec);
  if (ec || run_rel.empty()) run_rel = run_abs;
  std::vector<std::string> out(run.image_files.size());
  for (std::size_t i = 0; i < run.image_files.size(); ++i) {
    const fs::path file(run.image_files[i]);
    fs::path p = file.is_absolute() ? fs::relative(file, out_abs, ec) : (run_rel / file);
    if (p.empty()) p = file;
    out[i] = p.lexically_normal().generic_string();
    if (!csv_safe(out[i])) {
      throw Error({(run.dir / "images.csv").string(), static_cast<int>(i + 2), 2, "file"},
                  "image path '" + out[i] + "' cannot be written to labels.csv (contains ',', '\"' or a line break)");
    }
  }
  return out;
}

}  // namespace

void write_dataset(const fs::path& out_dir, const std::vector<LabeledRun>& runs, const Config& config,
                   const fs::path& trajectories_file) {
  std::error_code ec;
  fs::create_directories(out_dir, ec);
  if (ec) throw Error({out_dir.string()}, "cannot create output directory: " + ec.message());
  const fs::path out_abs = fs::absolute(out_dir);
  const int horizon = config.label.horizon;
  const int frames = config.label.history_frames;

  std::vector<std::vector<std::string>> image_paths;
  image_paths.reserve(runs.size());
  for (const LabeledRun& run : runs) {
    if (!csv_safe(run.name)) {
      throw Error({run.name}, "run name cannot be written to labels.csv (contains ',', '\"' or a line break)");
    }
    if (run.samples.size() > 0 && (run.samples.horizon != horizon || run.samples.frames != frames)) {
      throw Error({run.name}, "run was labeled with a different label.horizon or label.history_frames than the config");
    }
    image_paths.push_back(relative_image_paths(run, out_abs));
  }

  io::write_file_atomically(out_dir / "labels.csv", [&](std::ostream& out) {
    out << "run,segment,t,tau,x0,y0,yaw0";
    for (int j = 0; j < horizon; ++j) out << ",v_" << j << ",omega_" << j;
    for (int j = 1; j <= horizon; ++j) out << ",e_" << j;
    for (int f = 0; f < frames; ++f) out << ",image_" << f;
    out << ",source\n";
    std::string line;
    for (std::size_t r = 0; r < runs.size(); ++r) {
      const LabeledSamples& s = runs[r].samples;
      for (std::size_t i = 0; i < s.size(); ++i) {
        const double* v = runs[r].v_window(i);
        const double* omega = runs[r].omega_window(i);
        line.clear();
        line += runs[r].name;
        line += ',';
        line += std::to_string(s.segment[i]);
        for (double v : {s.t[i], s.tau[i], s.x0[i], s.y0[i], s.yaw0[i]}) {
          line += ',';
          line += io::format_double(v);
        }
        for (int j = 0; j < horizon; ++j) {
          line += ',';
          line += io::format_double(v[j]);
          line += ',';
          line += io::format_double(omega[j]);
        }
        for (int j = 0; j < horizon; ++j) {
          line += ',';
          line += io::format_double(s.deviations[i * static_cast<std::size_t>(horizon) + static_cast<std::size_t>(j)]);
        }
        for (int f = 0; f < frames; ++f) {
          line += ',';
          line += image_paths[r][static_cast<std::size_t>(s.images[i * static_cast<std::size_t>(frames) + static_cast<std::size_t>(f)])];
        }
        line += s.counterfactual[i] ? ",counterfactual\n" : ",executed\n";
        out << line;
      }
    }
  });

  if (!trajectories_file.empty()) {
    const ModelErrorLabeler labeler(config.model, config.label);
    io::write_file_atomically(trajectories_file, [&](std::ostream& out) {
      out << "run,segment,t,j,x_canonical,y_canonical,yaw_canonical,x_realized,y_realized,yaw_realized,error\n";
      DubinsModeld::States canonical, realized;
      std::string line;
      for (const LabeledRun& run : runs) {
        const LabeledSamples& s = run.samples;
        for (std::size_t i = 0; i < s.size(); ++i) {
          if (s.counterfactual[i]) continue;  // not driven: no realized trajectory in the log
          labeler.trajectories(run, i, canonical, realized);
          for (int j = 0; j <= s.horizon; ++j) {
            line.clear();
            line += run.name + ',' + std::to_string(s.segment[i]) + ',' + io::format_double(s.t[i]) + ',' + std::to_string(j);
            for (int c = 0; c < 3; ++c) line += ',' + io::format_double(canonical(j, c));
            for (int c = 0; c < 3; ++c) line += ',' + io::format_double(realized(j, c));
            const double e = labeler.state_error(canonical(j, 0) - realized(j, 0), canonical(j, 1) - realized(j, 1),
                                                 canonical(j, 2) - realized(j, 2));
            line += ',' + io::format_double(e) + '\n';
            out << line;
          }
        }
      }
    });
  }

  nlohmann::json summary;
  std::vector<double> all_tau, all_counterfactual_tau;
  DropCounts dropped;
  RunLogDrops log_drops;
  std::size_t grid_times = 0;
  nlohmann::json run_list = nlohmann::json::array();
  for (const LabeledRun& run : runs) {
    // Executed and counterfactual rows apart: samples + dropped.total = grid_times holds for the
    // executed ones, and their tau statistics describe what the robot did.
    std::vector<double> tau, counterfactual_tau;
    for (std::size_t i = 0; i < run.samples.size(); ++i)
      (run.samples.counterfactual[i] ? counterfactual_tau : tau).push_back(run.samples.tau[i]);
    all_tau.insert(all_tau.end(), tau.begin(), tau.end());
    all_counterfactual_tau.insert(all_counterfactual_tau.end(), counterfactual_tau.begin(), counterfactual_tau.end());
    dropped += run.dropped;
    log_drops.odometry_duplicates += run.log_drops.odometry_duplicates;
    log_drops.command_duplicates += run.log_drops.command_duplicates;
    log_drops.image_duplicates += run.log_drops.image_duplicates;
    grid_times += run.grid.size();
    run_list.push_back({{"run", run.name},
                        {"t_start", run.grid.t_start},
                        {"t_end", run.grid.t_end},
                        {"grid_times", run.grid.size()},
                        {"segments", run.grid.segments},
                        {"samples", tau.size()},
                        {"counterfactual_samples", counterfactual_tau.size()},
                        {"dropped", to_json(run.dropped)},
                        {"dropped_rows", to_json(run.log_drops)},
                        // t of labels.csv + time_offset_s = the run log's t in seconds (its epoch).
                        {"time_unit", to_string(run.time.unit)},
                        {"time_unit_from", run.time.unit_declared ? "run.yaml" : "detected"},
                        {"time_offset_s", run.time.offset_s},
                        {"tau", to_json(tau_stats(tau))},
                        {"counterfactual_tau", to_json(tau_stats(counterfactual_tau))}});
  }
  summary["samples"] = all_tau.size();
  summary["counterfactual_samples"] = all_counterfactual_tau.size();
  summary["counterfactual_tau"] = to_json(tau_stats(all_counterfactual_tau));
  summary["grid_times"] = grid_times;
  summary["dropped"] = to_json(dropped);
  summary["dropped_rows"] = to_json(log_drops);
  summary["tau"] = to_json(tau_stats(all_tau));
  summary["error_norm"] = to_string(config.label.error_norm);
  summary["horizon"] = horizon;
  summary["history_frames"] = frames;
  summary["history_spacing"] = config.label.history_spacing;
  summary["dt"] = config.model.dt;
  summary["runs"] = run_list;
  // A trajectories file inside the dataset directory is named relative to it (like labels.csv).
  const bool trajectories_inside = !trajectories_file.empty() && trajectories_file.parent_path() == out_dir;
  summary["files"] = {{"labels", "labels.csv"},
                      {"trajectories", trajectories_file.empty() ? nlohmann::json(nullptr)
                                       : trajectories_inside     ? nlohmann::json(trajectories_file.filename().string())
                                                                 : nlohmann::json(trajectories_file.string())}};
  summary["config"] = to_yaml(config);
  io::write_file_atomically(out_dir / "summary.json", summary.dump(2) + "\n");
}

}  // namespace mepnav
