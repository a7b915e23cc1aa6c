// The smallest use of the installed package: load the defaults, roll the canonical model out.
#include <mepnav/config.hpp>
#include <mepnav/model/dubins.hpp>

#include <cstdio>

int main() {
  const mepnav::Config config;  // the paper's defaults; mepnav::load_config("mepnav.yaml") reads a file
  const mepnav::DubinsModeld model(config.model);
  mepnav::DubinsModeld::Controls u(config.label.horizon, 2);
  u.col(0).setConstant(0.5);  // m/s
  u.col(1).setConstant(0.3);  // rad/s
  mepnav::DubinsModeld::States states;
  model.rollout(Eigen::Vector3d::Zero(), u, states);
  std::printf("after %d steps: x=%.3f y=%.3f yaw=%.3f\n", config.label.horizon, states(states.rows() - 1, 0),
              states(states.rows() - 1, 1), states(states.rows() - 1, 2));
  return states.allFinite() ? 0 : 1;
}
