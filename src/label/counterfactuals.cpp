#include "mepnav/label/counterfactuals.hpp"

#include <algorithm>
#include <cmath>
#include <ostream>
#include <string>

#include "mepnav/error.hpp"
#include "mepnav/io/atomic_file.hpp"
#include "mepnav/io/csv.hpp"

namespace mepnav {

void write_counterfactuals(const std::filesystem::path& path, const CounterfactualTable& table) {
  const auto h = static_cast<std::size_t>(table.horizon);
  io::write_file_atomically(path, [&](std::ostream& out) {
    out << "t,x0,y0,yaw0";
    for (std::size_t j = 0; j < h; ++j) out << ",v_" << j << ",omega_" << j;
    out << ",tau";
    for (std::size_t j = 1; j <= h; ++j) out << ",e_" << j;
    out << '\n';
    std::string line;
    for (std::size_t r = 0; r < table.size(); ++r) {
      line = io::format_double(table.t[r]);
      for (double x : {table.x0[r], table.y0[r], table.yaw0[r]}) line += ',' + io::format_double(x);
      for (std::size_t j = 0; j < h; ++j) {
        line += ',' + io::format_double(table.v[r * h + j]);
        line += ',' + io::format_double(table.omega[r * h + j]);
      }
      line += ',' + io::format_double(table.tau[r]);
      for (std::size_t j = 0; j < h; ++j) line += ',' + io::format_double(table.deviations[r * h + j]);
      line += '\n';
      out << line;
    }
  });
}

CounterfactualTable read_counterfactuals(const std::filesystem::path& path, int horizon) {
  const io::CsvTable csv = io::CsvTable::read(path.string());
  int h = 0;
  while (csv.has_column("v_" + std::to_string(h))) ++h;
  if (h == 0) throw Error({path.string(), 1, 0, "v_0"}, "missing column (a counterfactual needs at least one action)");
  if (horizon > 0 && h != horizon) {
    throw Error({path.string(), 1, 0, "v_" + std::to_string(std::min(h, horizon))},
                "the file holds sequences of " + std::to_string(h) + " actions but label.horizon is " +
                    std::to_string(horizon));
  }
  const std::size_t c_t = csv.column("t"), c_x = csv.column("x0"), c_y = csv.column("y0"), c_yaw = csv.column("yaw0"),
                    c_tau = csv.column("tau");
  std::vector<std::size_t> c_v, c_w, c_e;
  for (int j = 0; j < h; ++j) {
    c_v.push_back(csv.column("v_" + std::to_string(j)));
    c_w.push_back(csv.column("omega_" + std::to_string(j)));
    c_e.push_back(csv.column("e_" + std::to_string(j + 1)));
  }
  CounterfactualTable table;
  table.horizon = h;
  const std::size_t n = csv.rows();
  table.t.reserve(n);
  for (std::size_t r = 0; r < n; ++r) {
    table.t.push_back(csv.number(r, c_t));
    table.x0.push_back(csv.number(r, c_x));
    table.y0.push_back(csv.number(r, c_y));
    table.yaw0.push_back(csv.number(r, c_yaw));
    for (int j = 0; j < h; ++j) {
      table.v.push_back(csv.number(r, c_v[static_cast<std::size_t>(j)]));
      table.omega.push_back(csv.number(r, c_w[static_cast<std::size_t>(j)]));
    }
    double worst = 0.0;
    for (int j = 0; j < h; ++j) {
      const double e = csv.number(r, c_e[static_cast<std::size_t>(j)]);
      if (e < 0.0) {
        throw Error({path.string(), csv.line(r), static_cast<int>(c_e[static_cast<std::size_t>(j)]) + 1,
                     "e_" + std::to_string(j + 1)},
                    "a deviation cannot be negative, got " + io::format_double(e));
      }
      table.deviations.push_back(e);
      worst = std::max(worst, e);
    }
    const double tau = csv.number(r, c_tau);
    if (std::fabs(tau - worst) > 1e-9) {
      throw Error({path.string(), csv.line(r), static_cast<int>(c_tau) + 1, "tau"},
                  "tau " + io::format_double(tau) + " is not the maximum of the row's e_j (" + io::format_double(worst) +
                      ")");
    }
    table.tau.push_back(tau);
    table.line.push_back(csv.line(r));
  }
  return table;
}

}  // namespace mepnav
