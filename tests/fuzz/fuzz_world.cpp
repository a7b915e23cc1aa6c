// World files (docs/simulator.md): World::parse, then the questions physics and the renderer ask of
// an accepted world (terrain, collision, one small rendered frame at the start pose).
#include <cstdint>
#include <string>

#include <opencv2/core.hpp>

#include "mepnav/config.hpp"
#include "mepnav/error.hpp"
#include "mepnav/sim/renderer.hpp"
#include "mepnav/sim/world.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    const mepnav::sim::World world = mepnav::sim::World::parse(text, "w.yaml");
    const Eigen::Vector3d start = world.start();
    (void)world.terrain_at(start.x(), start.y());
    (void)world.box_hits_obstacle(start, 0.99, 0.67, 0.1);
    (void)world.box_inside_bounds(start, 0.99, 0.67);
    mepnav::CameraOptions camera = mepnav::Config{}.camera;
    camera.image_width = 16;
    camera.image_height = 12;
    mepnav::sim::Renderer renderer(world, camera, 1, 40.0);
    cv::Mat image;
    renderer.render(start, image);
    renderer.render(start + Eigen::Vector3d(1.0, -2.0, 0.5), image);
  } catch (const mepnav::Error&) {
  }
  return 0;
}
