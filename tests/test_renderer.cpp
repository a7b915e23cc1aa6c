#include "mepnav/sim/renderer.hpp"

#include <gtest/gtest.h>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <string>
#include <vector>

#include "mepnav/model/angles.hpp"
#include "mepnav/sim/world.hpp"

namespace mepnav::sim {
namespace {

World make_world(const std::string& body) {
  return World::parse("bounds: [-20, -20, 20, 20]\nstart: [0, 0, 0]\n" + body, "r.yaml");
}

cv::Mat render(const World& w, const Eigen::Vector3d& pose, std::uint64_t seed = 1,
               const CameraOptions& camera = CameraOptions{}) {
  Renderer r(w, camera, seed);
  cv::Mat out;
  r.render(pose, out);
  return out;
}

/// Pixels that differ between two frames (any channel).
cv::Mat changed(const cv::Mat& a, const cv::Mat& b) {
  cv::Mat diff, mask;
  cv::absdiff(a, b, diff);
  cv::Mat channels[3];
  cv::split(diff, channels);
  mask = (channels[0] > 0) | (channels[1] > 0) | (channels[2] > 0);
  return mask;
}

TEST(Renderer, FrameHasTheCameraSizeAndType) {
  const World w = make_world("");
  const cv::Mat f = render(w, {0, 0, 0});
  EXPECT_EQ(f.rows, 96);
  EXPECT_EQ(f.cols, 128);
  EXPECT_EQ(f.type(), CV_8UC3);
  // Sky above, ground below: the top row is bluer than the bottom row.
  const cv::Scalar top = cv::mean(f.row(0)), bottom = cv::mean(f.row(95));
  EXPECT_GT(top[0] - top[2], bottom[0] - bottom[2]);
}

TEST(Renderer, AnObstacleStraightAheadLandsInTheImageCentre) {
  const World empty = make_world("");
  const PinholeCamera cam{CameraOptions{}};
  for (double yaw : {0.0, 0.8, -2.0}) {
    const Eigen::Vector2d ahead(2.5 * std::cos(yaw), 2.5 * std::sin(yaw));
    const World tree = make_world("obstacles:\n  - {type: tree, center: [" + std::to_string(ahead.x()) + ", " +
                                  std::to_string(ahead.y()) + "], radius: 0.3, height: 4}\n");
    const cv::Mat mask = changed(render(empty, {0, 0, yaw}), render(tree, {0, 0, yaw}));
    ASSERT_GT(cv::countNonZero(mask), 100);
    const cv::Moments m = cv::moments(mask, true);
    EXPECT_NEAR(m.m10 / m.m00, cam.cx(), 1.0) << yaw;
    // At 2.5 m the trunk's foot is below the image centre (the optical axis meets the ground at
    // 2.84 m), so it covers the central pixels; its width matches the projection 2 fx tan(asin(r / d)).
    EXPECT_TRUE(mask.at<std::uint8_t>(47, 63));
    EXPECT_TRUE(mask.at<std::uint8_t>(48, 64));
    int cols = 0;
    for (int c = 0; c < mask.cols; ++c) cols += mask.at<std::uint8_t>(30, c) ? 1 : 0;
    EXPECT_NEAR(cols, 2 * cam.fx() * std::tan(std::asin(0.3 / 2.5)), 2.0);
    // The 4 m trunk reaches the top of the image; its foot is where project() puts the
    // nearest ground point of the trunk.
    int lowest = -1;
    for (int r = 0; r < mask.rows; ++r) if (mask.at<std::uint8_t>(r, 64)) lowest = r;
    Eigen::Vector2d foot;
    ASSERT_TRUE(cam.project({0, 0, yaw}, Eigen::Vector3d(ahead.x() * 2.2 / 2.5, ahead.y() * 2.2 / 2.5, 0), foot));
    EXPECT_NEAR(lowest, foot(1), 1.0);
    EXPECT_TRUE(mask.at<std::uint8_t>(0, 64));
  }
}

TEST(Renderer, ReportsTheObstaclesItDrewNotThoseHiddenOrOutOfView) {
  // 0: ahead; 1: straight behind the robot; 2: directly behind 0 and narrower (occluded);
  // 3: 60 degrees to the left (outside the 69-degree view); 4: ahead-right, in view.
  const World w = make_world(
      "obstacles:\n"
      "  - {type: shrub, center: [4, 0], radius: 0.8, height: 1.5}\n"
      "  - {type: shrub, center: [-4, 0], radius: 0.8, height: 1.5}\n"
      "  - {type: rock, center: [8, 0], radius: 0.3, height: 0.5}\n"
      "  - {type: shrub, center: [2.5, 4.33], radius: 0.5, height: 1}\n"
      "  - {type: tree, center: [6, -2], radius: 0.3, height: 4}\n");
  Renderer r(w, CameraOptions{}, 1);
  EXPECT_TRUE(r.drawn_obstacles().empty());
  cv::Mat out;
  r.render({0, 0, 0}, out);
  EXPECT_EQ(r.drawn_obstacles(), (std::vector<int>{0, 4}));
  // Turned to face the left shrub: it is drawn, the others are not in view.
  r.render({0, 0, kPi / 3}, out);
  EXPECT_EQ(r.drawn_obstacles(), (std::vector<int>{3}));
  // A pose that is not a number draws nothing.
  r.render({std::nan(""), 0, 0}, out);
  EXPECT_TRUE(r.drawn_obstacles().empty());
}

TEST(Renderer, LeftIsLeft) {
  const World empty = make_world("");
  const World shrub = make_world("obstacles:\n  - {type: shrub, center: [5, 2], radius: 0.6, height: 1}\n");
  const cv::Mat mask = changed(render(empty, {0, 0, 0}), render(shrub, {0, 0, 0}));
  const cv::Moments m = cv::moments(mask, true);
  ASSERT_GT(m.m00, 50);
  EXPECT_LT(m.m10 / m.m00, 40);
}

TEST(Renderer, ASeedFixesTheImage) {
  const World w = World::parse("bounds: [-20, -20, 20, 20]\nstart: [0, 0, 0]\n"
                               "terrain:\n  - {type: tall_grass, circle: {center: [6, -2], radius: 2}}\n"
                               "  - {type: mud, circle: {center: [3, 1], radius: 1}}\n"
                               "obstacles:\n  - {type: shrub, center: [6, 2], radius: 0.6, height: 1}\n", "s.yaml");
  const cv::Mat a = render(w, {0, 0, 0}, 7), b = render(w, {0, 0, 0}, 7), c = render(w, {0, 0, 0}, 8);
  EXPECT_EQ(cv::countNonZero(changed(a, b)), 0);
  EXPECT_GT(cv::countNonZero(changed(a, c)), 1000);  // light and colours vary with the seed
  // Re-rendering into the same buffer gives the same image (no state carried between frames).
  Renderer r(w, CameraOptions{}, 7);
  cv::Mat out;
  r.render({1, 1, 2.0}, out);
  r.render({0, 0, 0}, out);
  EXPECT_EQ(cv::countNonZero(changed(a, out)), 0);
}

TEST(Renderer, GrassAndShrubPixelsDiffer) {
  // The same footprint ahead, once as a tall-grass patch and once as a shrub.
  const World grass = make_world("terrain:\n  - {type: tall_grass, circle: {center: [4, 0], radius: 0.8}}\n");
  const World shrub = make_world("obstacles:\n  - {type: shrub, center: [4, 0], radius: 0.8, height: 0.6}\n");
  const World empty = make_world("");
  const cv::Mat ground = render(empty, {0, 0, 0});
  const cv::Mat g = render(grass, {0, 0, 0}), s = render(shrub, {0, 0, 0});
  const cv::Mat gm = changed(ground, g), sm = changed(ground, s);
  ASSERT_GT(cv::countNonZero(gm), 200);
  ASSERT_GT(cv::countNonZero(sm), 200);
  cv::Scalar gmean, gstd, smean, sstd;
  cv::meanStdDev(g, gmean, gstd, gm);
  cv::meanStdDev(s, smean, sstd, sm);
  const double dist = std::sqrt(std::pow(gmean[0] - smean[0], 2) + std::pow(gmean[1] - smean[1], 2) + std::pow(gmean[2] - smean[2], 2));
  EXPECT_GT(dist, 60.0) << "grass " << gmean << " shrub " << smean;
  EXPECT_GT(gmean[1], smean[1]);  // grass is the lighter green (BGR: index 1 is green)
  // Grass has vertical blades: along a row it changes more than down a column.
  auto gradient_ratio = [](const cv::Mat& img, const cv::Mat& mask) {
    double horiz = 0, vert = 0;
    cv::Mat grey;
    cv::extractChannel(img, grey, 1);
    for (int r = 1; r < img.rows; ++r)
      for (int c = 1; c < img.cols; ++c)
        if (mask.at<std::uint8_t>(r, c) && mask.at<std::uint8_t>(r - 1, c) && mask.at<std::uint8_t>(r, c - 1)) {
          horiz += std::abs(grey.at<std::uint8_t>(r, c) - grey.at<std::uint8_t>(r, c - 1));
          vert += std::abs(grey.at<std::uint8_t>(r, c) - grey.at<std::uint8_t>(r - 1, c));
        }
    return horiz / std::max(vert, 1.0);
  };
  EXPECT_GT(gradient_ratio(g, gm), 1.5);
  EXPECT_LT(gradient_ratio(s, sm), gradient_ratio(g, gm));
}

TEST(Renderer, InsideTallGrassTheLowerImageIsGrass) {
  const World grass = make_world("terrain:\n  - {type: tall_grass, circle: {center: [0, 0], radius: 10}}\n");
  const World empty = make_world("");
  CameraOptions low;
  low.mount_height = 0.5;
  const cv::Mat mask = changed(render(empty, {0, 0, 0}, 1, low), render(grass, {0, 0, 0}, 1, low));
  // Grass (0.6 m) is taller than this camera (0.5 m): everything below the horizon is grass.
  EXPECT_GT(cv::countNonZero(mask.rowRange(60, 96)), 0.99 * 36 * 128);
}

TEST(Renderer, FromInsideTallGrassTheDefaultCameraSeesAShrubAhead) {
  // The default camera (0.8 m) looks over the 0.6 m grass: a shrub 1.5 m ahead changes a large
  // part of the frame; the same shrub seen by a 0.5 m camera inside the grass changes nothing.
  const std::string grass = "terrain:\n  - {type: tall_grass, circle: {center: [0, 0], radius: 10}}\n";
  const World without = make_world(grass);
  const World with = make_world(grass + "obstacles:\n  - {type: shrub, center: [2.2, 0], radius: 0.7, height: 1.1}\n");
  const cv::Mat seen = changed(render(without, {0, 0, 0}), render(with, {0, 0, 0}));
  EXPECT_GT(cv::countNonZero(seen), 0.1 * 96 * 128);  // about 65 columns x 34 rows above the grass
  CameraOptions low;
  low.mount_height = 0.5;
  const cv::Mat hidden = changed(render(without, {0, 0, 0}, 1, low), render(with, {0, 0, 0}, 1, low));
  EXPECT_LT(cv::countNonZero(hidden), 0.02 * 96 * 128);
}

}  // namespace
}  // namespace mepnav::sim
