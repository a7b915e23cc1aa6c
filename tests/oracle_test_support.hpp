// The oracle tests' fixtures (test_oracle.cpp, test_shadow.cpp): an open 40 x 40 m world with extra
// YAML, and three candidate sequences whose model error is easy to reason about.
#pragma once

#include <Eigen/Core>
#include <string>

#include "mepnav/sim/world.hpp"

namespace mepnav::test {

inline sim::World oracle_world(const std::string& body) {
  return sim::World::parse("bounds: [-20, -20, 20, 20]\nstart: [0, 0, 0]\n" + body, "oracle.yaml");
}

/// Three sequences of H = 20: straight at v_max, a left arc, standing still.
inline void oracle_candidates(Eigen::ArrayXXf& v, Eigen::ArrayXXf& omega) {
  v.resize(3, 20);
  omega.resize(3, 20);
  v.row(0).setConstant(0.8f);
  omega.row(0).setZero();
  v.row(1).setConstant(0.8f);
  omega.row(1).setConstant(1.0f);
  v.row(2).setZero();
  omega.row(2).setZero();
}

}  // namespace mepnav::test
