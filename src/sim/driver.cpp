#include "mepnav/sim/driver.hpp"

#include <cmath>
#include <sstream>

#include "mepnav/io/csv.hpp"

namespace mepnav::sim {

std::string RunSummary::to_json() const {
  std::ostringstream s;
  s << "{\"driver\":\"" << driver << "\",\"minutes\":" << io::format_double(std::round(minutes * 1e4) / 1e4)
    << ",\"goals_reached\":" << goals_reached << ",\"goals_given\":" << goals_given
    << ",\"goals_timed_out\":" << goals_timed_out << ",\"collisions\":" << collisions << ",\"resets\":" << resets
    << ",\"boundary_contacts\":" << boundary_contacts << ",\"planner_stops\":" << planner_stops
    << ",\"steps\":" << steps << ",\"frames\":" << frames
    << ",\"distance_m\":" << io::format_double(std::round(distance_m * 1e3) / 1e3) << "}";
  return s.str();
}

Rect driver_region(const World& world, const std::string& name) {
  if (!name.empty()) return world.region(name);
  Rect r = world.bounds();
  r.xmin += 1; r.ymin += 1; r.xmax -= 1; r.ymax -= 1;
  if (!(r.xmin < r.xmax && r.ymin < r.ymax)) r = world.bounds();
  return r;
}

}  // namespace mepnav::sim
