// Twist import: the SE(2) integrator against closed forms, the twist CSV reader's errors, and an
// import that produces a run log read_run_log accepts.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>

#include "mepnav/error.hpp"
#include "mepnav/log/run_log.hpp"
#include "mepnav/log/twist_import.hpp"
#include "test_support.hpp"

namespace mepnav {
namespace {

namespace fs = std::filesystem;

TwistSeries constant_twist(double vx, double vy, double wz, double dt, int n) {
  TwistSeries s;
  for (int i = 0; i < n; ++i) {
    s.t.push_back(i * dt);
    s.vx.push_back(vx);
    s.vy.push_back(vy);
    s.wz.push_back(wz);
  }
  return s;
}

TEST(TwistImport, ConstantTwistFollowsTheExactCircle) {
  // v = 0.5 m/s, w = 0.25 rad/s: a circle of radius 2 m about (0, 2), exact at any step size.
  const auto odo = integrate_body_twist(constant_twist(0.5, 0.0, 0.25, 0.1, 201));
  for (std::size_t i = 0; i < odo.size(); ++i) {
    const double th = 0.25 * odo.t[i];
    EXPECT_NEAR(odo.x[i], 2.0 * std::sin(th), 1e-9);
    EXPECT_NEAR(odo.y[i], 2.0 - 2.0 * std::cos(th), 1e-9);
    EXPECT_NEAR(odo.yaw[i], th, 1e-12);
  }
}

TEST(TwistImport, SidewaysAndBackwardsTwistInBodyFrame) {
  // Start facing +y (yaw = pi/2): body vx = -1 moves along -y, body vy = +1 moves along -x.
  const auto odo = integrate_body_twist(constant_twist(-1.0, 1.0, 0.0, 0.01, 101), 1.0, 2.0, M_PI / 2);
  EXPECT_NEAR(odo.x.back(), 1.0 - 1.0, 1e-9);
  EXPECT_NEAR(odo.y.back(), 2.0 - 1.0, 1e-9);
  EXPECT_NEAR(odo.yaw.back(), M_PI / 2, 1e-12);
}

TEST(TwistImport, ReaderErrors) {
  test::TempDir temp;
  auto error_of = [&](const std::string& text) -> std::string {
    std::ofstream(temp / "twist.csv") << text;
    try {
      read_twist_csv((temp / "twist.csv").string());
    } catch (const Error& e) {
      return e.message() + " @" + std::to_string(e.where().line) + ":" + e.where().field;
    }
    return "no error";
  };
  EXPECT_EQ(error_of("#sec,nsec,vx [m/s],vy [m/s],wz [rad/s]\n1,0,0,0,0\n1,5,0,0,0\n"), "no error");
  EXPECT_EQ(error_of("#sec,nsec,vx [m/s],wz [rad/s]\n1,0,0,0\n"),
            "missing column (expected 'vy' or 'vy [unit]') @1:vy");
  EXPECT_EQ(error_of("#sec,nsec,vx,vy,wz\n1,1000000000,0,0,0\n"), "expected an integer in [0, 1e9), got '1000000000' @2:nsec");
  EXPECT_EQ(error_of("#sec,nsec,vx,vy,wz\n1,5,0,0,0\n1,5,0,0,0\n"),
            "duplicate timestamp; timestamps must be strictly increasing @3:sec");
  EXPECT_EQ(error_of("#sec,nsec,vx,vy,wz\n1,5,0,x,0\n"), "expected a finite number, got 'x' @2:vy");
  EXPECT_EQ(error_of("#sec,nsec,vx,vy,wz\n"), "empty stream: no data rows after the header @0:");
}

TEST(TwistImport, WritesARunLogThatReadsBack) {
  test::TempDir temp;
  std::ofstream(temp / "cmd.csv") << "#sec,nsec,vx [m/s],vy [m/s],vz,wx,wy,wz [rad/s]\n"
                                     "100,0,0.5,0,0,0,0,0.1\n100,500000000,0.5,0,0,0,0,0.1\n101,0,0.5,0,0,0,0,0.1\n";
  std::ofstream(temp / "meas.csv") << "#sec,nsec,vx [m/s],vy [m/s],vz,wx,wy,wz [rad/s]\n"
                                      "100,100000000,0.4,0,0,0,0,0\n100,600000000,0.4,0,0,0,0,0\n"
                                      "101,100000000,0.4,0,0,0,0,0\n";
  const RunLog log = import_twist_run((temp / "cmd.csv").string(), (temp / "meas.csv").string(), temp / "run");
  ASSERT_EQ(log.commands.size(), 3u);
  EXPECT_DOUBLE_EQ(log.commands.t[1], 0.5);
  EXPECT_DOUBLE_EQ(log.commands.omega[2], 0.1);
  ASSERT_EQ(log.odometry.size(), 3u);
  EXPECT_NEAR(log.odometry.x[2], 0.4, 1e-12);
  // Images every 0.1 s over [0.1, 1.0], the range both files cover.
  ASSERT_EQ(log.images.size(), 10u);
  EXPECT_NEAR(log.images.t.front(), 0.1, 1e-12);
  EXPECT_EQ(log.images.file[3], "images/000003.png");
  const RunLog back = read_run_log(temp / "run");
  EXPECT_EQ(back.odometry.x, log.odometry.x);
  EXPECT_EQ(back.images.file, log.images.file);
  EXPECT_NE(back.run_yaml.find("time_origin: 100"), std::string::npos) << back.run_yaml;
}

}  // namespace
}  // namespace mepnav
