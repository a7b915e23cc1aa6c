// The self-supervised model-error labeler (paper "Problem Formulation", Eq. 1, and "Dataset
// Collection"): a run log is resampled onto a uniform dt grid, and every grid time k whose whole
// window lies in valid data becomes one sample
//   (images I_k, I_{k-n}, ..., I_{k-mn};  actions u_k .. u_{k+H-1};  tau_k)
// with tau_k = max_{j=0..H} || x_j - xhat_{k+j} ||, x the canonical (Dubins, Eq. 7) rollout of the
// actions from xhat_k and xhat the realized (odometry) states. docs/labeling.md has the math and
// every choice made where the paper is silent; docs/data-format.md the output files.
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

#include "mepnav/config.hpp"
#include "mepnav/label/counterfactuals.hpp"
#include "mepnav/label/odometry_interpolator.hpp"
#include "mepnav/log/run_log.hpp"
#include "mepnav/model/dubins.hpp"
#include "mepnav/model/trajectory_error.hpp"

namespace mepnav {

/// A run's streams on the grid t_k = t_start + k dt, k = 0 .. size()-1. Every array has one entry
/// per grid time (index k).
struct ResampledRun {
  double t_start = 0.0;   ///< s, the latest first timestamp of the three streams (commands + delay)
  double t_end = 0.0;     ///< s, the earliest last timestamp of the three streams (commands + delay)
  double dt = 0.1;        ///< s, model.dt
  Eigen::ArrayXd t;       ///< s, t_start + k dt
  Eigen::ArrayXd x, y;    ///< m, odometry interpolated linearly
  Eigen::ArrayXd yaw;     ///< rad, odometry yaw unwrapped, interpolated, wrapped to (-pi, pi]
  /// m/s, the command acting over [t_k, t_k + dt): label.command_interpolation linear samples the
  /// commands at t_k - model.delay (linear interpolation); hold averages the held command signal
  /// over [t_k - delay, t_k - delay + dt) (average_held_command), which is the held sample itself
  /// when no command is sent inside that interval.
  Eigen::ArrayXd v;
  Eigen::ArrayXd omega;   ///< rad/s, likewise
  std::vector<int> image;    ///< index into RunLog::images of the nearest image within
                             ///< label.image_tolerance, or -1
  std::vector<int> segment;  ///< 0-based segment of the grid time, or -1 if it lies inside a gap
  int segments = 0;          ///< number of segments
  std::size_t size() const { return static_cast<std::size_t>(t.size()); }
};

/// Why a grid time yields no sample. Each grid time without a sample is counted under exactly one
/// reason, the first that applies in this order.
struct DropCounts {
  std::size_t in_gap = 0;                        ///< t_k lies inside a gap > max_gap of some stream
  std::size_t history_before_segment_start = 0;  ///< k - m n is before the first grid time of k's segment
  std::size_t horizon_past_segment_end = 0;      ///< k + H is past the last grid time of k's segment
  std::size_t no_image = 0;                      ///< no image within image_tolerance of t_k
  std::size_t no_history_image = 0;              ///< ... of one of t_{k-n}, ..., t_{k-mn}
  /// Not a grid time and not in total(): rows of counterfactuals.csv whose t is not the grid time
  /// of an executed sample (off the grid, past its ends, or a grid time dropped above).
  std::size_t counterfactual_without_sample = 0;
  /// Grid times without a sample (samples + total() = grid times).
  std::size_t total() const {
    return in_gap + history_before_segment_start + horizon_past_segment_end + no_image + no_history_image;
  }
  DropCounts& operator+=(const DropCounts& o);
};

/// The samples of one run, as structures of arrays; N = size(), C = counterfactual_count().
///
/// Memory layout: every array with one entry per sample (row s = 0 .. N-1) is indexed by s; the
/// (N, H) and (N, frames) arrays are row-major. The actions are not stored per sample: an executed
/// sample's actions u_k .. u_{k+H-1} are the H consecutive grid commands ResampledRun::v / omega
/// from its grid index k, and only the counterfactual rows, whose actions are not on the grid, keep
/// theirs, in counterfactual_v / counterfactual_omega. LabeledRun::v_window / omega_window give
/// either as a pointer to H consecutive values.
struct LabeledSamples {
  int horizon = 0;  ///< H
  int frames = 0;   ///< m + 1
  std::vector<std::size_t> grid_index;  ///< k of each sample
  std::vector<int> segment;             ///< segment of each sample
  std::vector<double> t, tau;           ///< s; model error (Eq. 1), m (or m + w rad for pose)
  /// Row-major (N, H): the per-step deviations, e_{j+1} of sample s is deviations[s * H + j]
  /// (trajectory_deviations, paper Eq. 1's terms; e_0 = 0 is not stored). tau[s] is exactly their
  /// maximum.
  std::vector<double> deviations;
  /// (N) 1 for a counterfactual row (docs/data-format.md, counterfactuals.csv), 0 for an executed one.
  std::vector<std::uint8_t> counterfactual;
  std::vector<double> x0, y0, yaw0;     ///< realized start state xhat_k, yaw0 wrapped to (-pi, pi]
  /// (C) the rows s with counterfactual[s] == 1, increasing.
  std::vector<std::size_t> counterfactual_rows;
  /// Row-major (C, H): action j of the counterfactual row counterfactual_rows[c] is
  /// counterfactual_v[c * H + j], counterfactual_omega[c * H + j]. Executed samples' actions are on
  /// the grid (see above).
  std::vector<double> counterfactual_v, counterfactual_omega;
  /// Row-major (N, frames): image f of sample s is images[s * frames + f], an index into
  /// RunLog::images; f = 0 is the current image (grid time k), f = i is grid time k - i n.
  std::vector<int> images;
  std::size_t size() const { return t.size(); }
  /// Reserves every array for n samples of which `counterfactual` are counterfactual rows (horizon
  /// and frames must be set).
  void reserve(std::size_t n, std::size_t counterfactual = 0);
  /// Rows with counterfactual[s] == 1; size() - counterfactual_count() are executed samples.
  std::size_t counterfactual_count() const;
};

/// Strings packed into one character buffer: string i is chars[ends[i - 1], ends[i]), with
/// ends[-1] taken as 0. Two allocations instead of one per string (an hour's 36,000 image file
/// names copied one by one were about a sixth of the labeling time once the actions were no longer
/// copied: docs/performance.md, "Session 14: labeler").
struct PackedStrings {
  std::string chars;
  std::vector<std::size_t> ends;
  std::size_t size() const { return ends.size(); }
  std::string_view operator[](std::size_t i) const {
    const std::size_t begin = i == 0 ? 0 : ends[i - 1];
    return std::string_view(chars).substr(begin, ends[i] - begin);
  }
  /// Replaces the contents by `strings`.
  void assign(const std::vector<std::string>& strings);
};

/// One labeled run.
struct LabeledRun {
  std::string name;                      ///< the run as the user named it (labels.csv column `run`)
  std::filesystem::path dir;             ///< RunLog::dir, image files are relative to it
  PackedStrings image_files;             ///< RunLog::images.file, image i is image_files[i]
  ResampledRun grid;
  LabeledSamples samples;
  DropCounts dropped;      ///< grid times without a sample, by reason
  RunLogDrops log_drops;   ///< rows the run-log reader dropped (duplicates), copied from RunLog
  RunLogTime time;         ///< the files' time unit and the offset subtracted, copied from RunLog

  /// Sample s's H actions u_k .. u_{k+H-1} (labels.csv v_0 .. v_{H-1}): a pointer to H consecutive
  /// values, into grid.v from the sample's grid index k for an executed sample, into
  /// samples.counterfactual_v for a counterfactual row (found by a binary search over
  /// samples.counterfactual_rows). Valid while the run is not modified.
  const double* v_window(std::size_t s) const;
  /// Likewise for omega (labels.csv omega_0 .. omega_{H-1}).
  const double* omega_window(std::size_t s) const;
};

/// At most this many grid times per run (checked before allocating; 1e5 s at dt = 0.01 s).
inline constexpr double kMaxGridTimes = 1e7;

/// Resamples log onto the dt grid (docs/labeling.md, "Resampling"). Throws mepnav::Error when the
/// log is invalid (validate_run_log), when the three streams do not overlap in time, or when the
/// grid would have more than kMaxGridTimes times.
ResampledRun resample_run(const RunLog& log, const ModelOptions& model, const LabelOptions& label);

/// Turns run logs into samples. Holds the options and the canonical model; label() is const and
/// keeps no state, so one labeler may label several runs (also from several threads).
class ModelErrorLabeler {
 public:
  /// Throws mepnav::Error when the options are out of range (check(ModelOptions), check(LabelOptions)).
  ModelErrorLabeler(const ModelOptions& model, const LabelOptions& label);

  /// Labels one run. `name` is the run's name in labels.csv (defaults to log.dir as a string).
  /// When log.dir holds counterfactuals.csv (a simulated run recorded with --counterfactual), its
  /// rows are read and added as by add_counterfactuals.
  LabeledRun label(const RunLog& log, const std::string& name = "") const;

  /// Adds the counterfactual sequences of `table` to an executed-only run (docs/labeling.md,
  /// "Counterfactual samples"): a row whose t is within 1 microsecond of the grid time of an
  /// executed sample becomes a sample right after it with counterfactual = 1, the executed
  /// sample's grid index, segment, t, start state and images, and the row's actions, tau and
  /// deviations. Every other row is counted in run.dropped.counterfactual_without_sample. `file`
  /// names the table in messages. Throws mepnav::Error when the table's horizon is not
  /// label.horizon or the run already has counterfactual rows.
  void add_counterfactuals(LabeledRun& run, const CounterfactualTable& table, const std::string& file = "") const;

  /// The state error of the configured norm between a canonical and a realized state, d =
  /// canonical - realized (mepnav::state_error with norm(), model/trajectory_error.hpp):
  ///   pose:     sqrt(dx^2 + dy^2 + (w wrap(dyaw))^2),  w = label.heading_weight
  ///   position: sqrt(dx^2 + dy^2)
  double state_error(double dx, double dy, double dyaw) const;
  /// The configured norm (label.error_norm, label.heading_weight).
  const StateErrorNorm& norm() const { return norm_; }

  /// The canonical and realized trajectories of sample s of run: (H + 1, 3) each, row j = state at
  /// grid time k + j as (x, y, yaw), yaw wrapped to (-pi, pi]. The sample's tau is the maximum of
  /// state_error over the rows.
  void trajectories(const LabeledRun& run, std::size_t s, DubinsModeld::States& canonical,
                    DubinsModeld::States& realized) const;

  const ModelOptions& model_options() const { return model_options_; }
  const LabelOptions& label_options() const { return label_; }

 private:
  ModelOptions model_options_;
  LabelOptions label_;
  StateErrorNorm norm_;
  DubinsModeld model_;
};

/// Summary statistics of tau: min, mean, p50, p95, max (percentiles by linear interpolation between
/// order statistics, as numpy's default). All zero with count = 0 when there are no samples.
struct TauStats {
  std::size_t count = 0;
  double min = 0, mean = 0, p50 = 0, p95 = 0, max = 0;
};
TauStats tau_stats(std::vector<double> tau);

/// Writes the dataset into out_dir, each file atomically:
///   labels.csv    run,segment,t,tau,x0,y0,yaw0,v_0,omega_0,...,v_{H-1},omega_{H-1},e_1,...,e_H,
///                 image_0,...,image_m,source
///                 image paths relative to out_dir (image_0 current); source executed|counterfactual
///   summary.json  samples, dropped by reason, tau stats, the config (YAML text), per-run figures
/// and, when trajectories_file is not empty, the canonical and realized trajectory of every
/// executed sample (docs/data-format.md). `config` must be the configuration the runs were labeled
/// with.
/// Throws mepnav::Error when a run name or image path cannot be written as a CSV field.
void write_dataset(const std::filesystem::path& out_dir, const std::vector<LabeledRun>& runs, const Config& config,
                   const std::filesystem::path& trajectories_file = {});

}  // namespace mepnav
