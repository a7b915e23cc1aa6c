// counterfactuals.csv: candidate action sequences a simulator tried from logged states, each with
// its exact model error (paper Eq. 1) from a noise-free probe of the true state (issue 11 item 5,
// docs/data-format.md). The simulator writes it into the run directory (sim/counterfactual.hpp);
// the labeler turns its rows into extra samples with source = counterfactual. Real robots never
// have this file.
#pragma once

#include <cstddef>
#include <filesystem>
#include <vector>

namespace mepnav {

/// The rows of counterfactuals.csv, as structures of arrays; N = size(), H = horizon.
struct CounterfactualTable {
  int horizon = 0;                   ///< H
  std::vector<double> t;             ///< s, the control step's time (the run's clock)
  std::vector<double> x0, y0, yaw0;  ///< m, m, rad: the TRUE pose at t (yaw on any branch)
  /// Row-major (N, H): action j of row r is v[r * H + j], omega[r * H + j] (m/s, rad/s), the
  /// command sent at t + j dt.
  std::vector<double> v, omega;
  std::vector<double> tau;           ///< m (pose: m + w rad), max of the row's deviations
  /// Row-major (N, H): e_{j+1} of row r is deviations[r * H + j], metres.
  std::vector<double> deviations;
  std::vector<int> line;             ///< 1-based line in the file (for messages); 0 when built in memory
  std::size_t size() const { return t.size(); }
};

/// Writes table to path atomically: header
///   t,x0,y0,yaw0,v_0,omega_0,...,v_{H-1},omega_{H-1},tau,e_1,...,e_H
/// and one row per entry, numbers in the shortest form that reads back exactly.
void write_counterfactuals(const std::filesystem::path& path, const CounterfactualTable& table);

/// Reads counterfactuals.csv. The horizon is the number of v_j columns; it must equal `horizon`
/// (label.horizon) when horizon > 0. Throws mepnav::Error naming the file, line, column and field
/// for a missing column (v_j, omega_j, e_j for every j < H, t, x0, y0, yaw0, tau), a value that is
/// not a finite number, a tau that is not the maximum of the row's e_j (to 1e-9 m), or a horizon
/// that differs from `horizon`.
CounterfactualTable read_counterfactuals(const std::filesystem::path& path, int horizon = 0);

}  // namespace mepnav
