#include "mepnav/camera.hpp"

#include <gtest/gtest.h>

#include <cmath>

#include "mepnav/error.hpp"

namespace mepnav {
namespace {

constexpr double kPi = 3.14159265358979323846;

TEST(Camera, IntrinsicsFromFieldOfView) {
  CameraOptions o;  // 128 x 96, 69 degrees
  PinholeCamera cam(o);
  EXPECT_NEAR(cam.fx(), 64.0 / std::tan(0.5 * 69.0 * kPi / 180.0), 1e-9);
  EXPECT_DOUBLE_EQ(cam.fy(), cam.fx());
  EXPECT_DOUBLE_EQ(cam.cx(), 63.5);
  EXPECT_DOUBLE_EQ(cam.cy(), 47.5);
  EXPECT_NEAR(cam.hfov(), 69.0 * kPi / 180.0, 1e-12);
  o.fx = 100; o.fy = 90; o.cx = 60; o.cy = 50;
  PinholeCamera given(o);
  EXPECT_DOUBLE_EQ(given.fx(), 100);
  EXPECT_DOUBLE_EQ(given.fy(), 90);
  EXPECT_DOUBLE_EQ(given.cx(), 60);
  EXPECT_DOUBLE_EQ(given.cy(), 50);
}

TEST(Camera, RejectsBadOptions) {
  CameraOptions o;
  o.hfov_deg = 0;
  EXPECT_THROW(PinholeCamera{o}, Error);
}

TEST(Camera, PointsStraightAheadSitAtTheCentreColumnAndShowThePitch) {
  CameraOptions o;
  o.pitch_deg = 10;
  o.mount_height = 0.5;
  o.mount_forward = 0.2;
  PinholeCamera cam(o);
  const double p = 10 * kPi / 180;
  for (double yaw : {0.0, 1.0, -2.5}) {
    const Eigen::Vector3d pose(3.0, -1.0, yaw);
    const Eigen::Vector2d dir(std::cos(yaw), std::sin(yaw));
    auto ahead = [&](double dist, double z) {
      const Eigen::Vector2d xy = pose.head<2>() + (0.2 + dist) * dir;
      return Eigen::Vector3d(xy(0), xy(1), z);
    };
    Eigen::Vector2d px;
    // A ground point where the optical axis meets the ground is the image centre.
    ASSERT_TRUE(cam.project(pose, ahead(0.5 / std::tan(p), 0.0), px));
    EXPECT_NEAR(px(0), cam.cx(), 1e-9);
    EXPECT_NEAR(px(1), cam.cy(), 1e-9);
    // A point at camera height far ahead (the horizon) is above the centre by fy tan(pitch).
    ASSERT_TRUE(cam.project(pose, ahead(1e6, 0.5), px));
    EXPECT_NEAR(px(0), cam.cx(), 1e-6);
    EXPECT_NEAR(px(1), cam.cy() - cam.fy() * std::tan(p), 1e-4);
    // A ground point 2 m ahead (nearer than where the axis meets the ground, 2.84 m) lies below
    // the image centre by fy tan(atan(h / d) - pitch).
    ASSERT_TRUE(cam.project(pose, ahead(2.0, 0.0), px));
    EXPECT_NEAR(px(0), cam.cx(), 1e-9);
    EXPECT_NEAR(px(1), cam.cy() + cam.fy() * std::tan(std::atan(0.5 / 2.0) - p), 1e-9);
    EXPECT_GT(px(1), cam.cy());
    // Left of the robot is left in the image.
    const Eigen::Vector2d left(-std::sin(yaw), std::cos(yaw));
    const Eigen::Vector2d xy = pose.head<2>() + 5.0 * dir + 1.0 * left;
    ASSERT_TRUE(cam.project(pose, Eigen::Vector3d(xy(0), xy(1), 0.0), px));
    EXPECT_LT(px(0), cam.cx());
  }
}

TEST(Camera, BehindTheCameraDoesNotProject) {
  CameraOptions o;
  o.mount_height = 0.5;  // the points below are placed relative to this height
  const PinholeCamera cam(o);
  Eigen::Vector2d px(-7, -7);
  EXPECT_FALSE(cam.project(Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(-2, 0, 0.5), px));
  EXPECT_EQ(px(0), -7);
  EXPECT_FALSE(cam.project(Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(0, 1, 0.5 + 1e-9), px));
}

TEST(Camera, RayAndProjectRoundTrip) {
  CameraOptions o;
  o.pitch_deg = 12;
  o.mount_forward = 0.3;
  PinholeCamera cam(o);
  const Eigen::Vector3d pose(-4.0, 2.0, 2.2);
  for (double u : {0.0, 10.5, 63.5, 127.0}) {
    for (double v : {0.0, 30.0, 47.5, 95.0}) {
      const Eigen::Vector3d d = cam.ray(pose, u, v);
      EXPECT_NEAR(d.norm(), 1.0, 1e-12);
      for (double s : {0.5, 4.0, 40.0}) {
        Eigen::Vector2d px;
        ASSERT_TRUE(cam.project(pose, cam.position(pose) + s * d, px));
        EXPECT_NEAR(px(0), u, 1e-9);
        EXPECT_NEAR(px(1), v, 1e-9);
        EXPECT_TRUE(cam.in_image(px));
      }
    }
  }
  // The rotation's third column is the optical axis, the ray through the principal point.
  const Eigen::Vector3d axis = cam.rotation(pose).col(2);
  EXPECT_NEAR((axis - cam.ray(pose, cam.cx(), cam.cy())).norm(), 0.0, 1e-12);
}

}  // namespace
}  // namespace mepnav
