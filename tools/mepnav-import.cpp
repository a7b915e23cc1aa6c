// mepnav-import: a ROS bag (rosbag2 .db3 / MCAP folder or file, ROS 1 .bag) -> a run log that
// mepnav-label and mepnav-calibrate read. docs/bags.md.
#include <iostream>
#include <string>

#include "cli_common.hpp"
#include "mepnav/bag/import.hpp"
#include "mepnav/config.hpp"

int main(int argc, char** argv) {
  CLI::App app{"Import a ROS bag (rosbag2 sqlite3 or MCAP, ROS 1 bag 2.0) into a run log directory", "mepnav-import"};
  std::string bag, out_dir, config_path;
  bool list = false;
  app.add_option("--bag", bag, "rosbag2 folder (metadata.yaml), .db3, .mcap or ROS 1 .bag file")->required();
  app.add_option("--out", out_dir, "run directory to write odometry.csv, commands.csv, images.csv, images/, run.yaml");
  app.add_option("--config", config_path, "mepnav.yaml with an import: section (topics, time sources, ...)");
  app.add_flag("--list", list, "print the bag's topics, types, message counts, rates and time span, then exit");

  return mepnav::cli::run(app, argc, argv, [&] {
    if (list) {
      mepnav::bag::print_summary(mepnav::bag::summarize_bag(bag), std::cout);
      return;
    }
    if (out_dir.empty()) throw mepnav::Error("--out is required (or --list to only look at the bag)");
    const mepnav::Config config = mepnav::load_config_or_default(config_path);
    const auto r = mepnav::bag::import_bag(bag, config.import, out_dir, &std::cerr);
    for (const auto* s : {&r.odometry, &r.commands, &r.images}) {
      std::cerr << "mepnav-import: " << s->topic << " (" << s->type << ", time: " << s->time_source << "): "
                << s->messages << " messages, " << s->rows << " rows; dropped " << s->outside_window
                << " outside the window, " << s->skipped_by_rate << " by image rate, " << s->bad_images
                << " bad images, " << s->duplicate_times << " repeated times; " << s->reordered << " reordered\n";
    }
    std::cout << "imported " << r.odometry.rows << " odometry, " << r.commands.rows << " command and "
              << r.images.rows << " image rows from " << bag << " into " << out_dir << " (" << r.messages_read
              << " messages read)\n";
  });
}
