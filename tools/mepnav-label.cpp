// mepnav-label: run logs -> model-error dataset (labels.csv + summary.json). docs/labeling.md.
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <set>
#include <string>
#include <vector>

#include "cli_common.hpp"
#include "mepnav/config.hpp"
#include "mepnav/error.hpp"
#include "mepnav/io/atomic_directory.hpp"
#include "mepnav/label/labeler.hpp"
#include "mepnav/log/run_log.hpp"

int main(int argc, char** argv) {
  CLI::App app{"Label run logs with the model error tau (paper Eq. 1): writes labels.csv and summary.json",
               "mepnav-label"};
  std::vector<std::string> logs;
  std::string out_dir, config_path, trajectories;
  bool drop_duplicates = false;
  std::string image_check = "decode";
  app.add_option("--log", logs, "run directory (odometry.csv, commands.csv, images.csv); repeat for several")
      ->required();
  app.add_option("--out", out_dir, "dataset directory to write labels.csv and summary.json into")->required();
  app.add_option("--config", config_path, "mepnav.yaml (model: and label: sections); defaults when omitted");
  app.add_option("--trajectories", trajectories, "also write every sample's canonical and realized trajectory (CSV)");
  app.add_flag("--drop-duplicate-timestamps", drop_duplicates,
               "drop rows whose timestamp repeats the previous row's (counted in summary.json) instead of failing");
  app.add_option("--image-check", image_check, "how to verify image files: decode (default), signature, none")
      ->check(CLI::IsMember({"decode", "signature", "none"}));

  return mepnav::cli::run(app, argc, argv, [&] {
    const mepnav::Config config = mepnav::load_config_or_default(config_path);
    const mepnav::ModelErrorLabeler labeler(config.model, config.label);
    mepnav::RunLogReadOptions read_options;
    read_options.duplicates =
        drop_duplicates ? mepnav::DuplicateTimestamps::kDropAndCount : mepnav::DuplicateTimestamps::kReject;
    read_options.image_check = image_check == "none"        ? mepnav::ImageCheck::kNone
                               : image_check == "signature" ? mepnav::ImageCheck::kSignature
                                                            : mepnav::ImageCheck::kDecode;
    std::set<std::string> seen;
    std::vector<mepnav::LabeledRun> runs;
    for (const std::string& dir : logs) {
      if (!seen.insert(dir).second) throw mepnav::Error({dir}, "run given twice with --log");
      std::cerr << "mepnav-label: reading " << dir << "\n";
      const mepnav::RunLog log = mepnav::read_run_log(dir, read_options);
      if (log.time.unit != mepnav::TimeUnit::kSeconds || log.time.offset_s != 0) {
        std::cerr << "mepnav-label: " << dir << ": t in " << mepnav::to_string(log.time.unit) << " ("
                  << (log.time.unit_declared ? "run.yaml" : "detected") << "), " << log.time.offset_s
                  << " s subtracted (summary.json: time_offset_s)\n";
      }
      runs.push_back(labeler.label(log, dir));
      const auto& run = runs.back();
      std::cerr << "mepnav-label: " << dir << ": " << run.grid.size() << " grid times, " << run.grid.segments
                << " segment(s), " << run.samples.size() - run.samples.counterfactual_count() << " samples, "
                << run.dropped.total() << " grid times without a sample, " << run.log_drops.total()
                << " duplicate rows dropped";
      if (run.samples.counterfactual_count() + run.dropped.counterfactual_without_sample > 0)
        std::cerr << "; counterfactuals.csv: " << run.samples.counterfactual_count() << " samples, "
                  << run.dropped.counterfactual_without_sample << " rows without an executed sample";
      std::cerr << "\n";
    }
    // labels.csv and summary.json are replaced together: written into a hidden sibling directory,
    // fsync'ed and swapped in (issue 14, defect 10: a kill mixed a new labels.csv with an old summary).
    // A --trajectories file inside the output directory is written into the new directory too (written
    // to the old one, it made the swap fail: "Directory not empty" when the directory did not exist).
    namespace fs = std::filesystem;
    const fs::path out_abs = fs::absolute(out_dir).lexically_normal();
    const fs::path traj_abs = trajectories.empty() ? fs::path() : fs::absolute(trajectories).lexically_normal();
    const bool trajectories_inside =
        !trajectories.empty() && traj_abs.parent_path() == (out_abs.has_filename() ? out_abs : out_abs.parent_path());
    mepnav::io::replace_directory_atomically(out_dir, [&](const fs::path& temp) {
      mepnav::write_dataset(temp, runs, config,
                            trajectories_inside ? (temp / traj_abs.filename()).string() : trajectories);
    });

    std::size_t samples = 0, grid = 0;
    mepnav::DropCounts dropped;
    std::vector<double> tau;
    for (const auto& run : runs) {  // executed samples (counterfactual rows are reported per run above)
      grid += run.grid.size();
      dropped += run.dropped;
      for (std::size_t i = 0; i < run.samples.size(); ++i)
        if (!run.samples.counterfactual[i]) tau.push_back(run.samples.tau[i]);
    }
    samples = tau.size();
    const mepnav::TauStats stats = mepnav::tau_stats(tau);
    if (samples == 0) {
      std::cerr << "mepnav-label: warning: no samples (see 'dropped' in " << out_dir << "/summary.json)\n";
    }
    char tau_text[160] = "tau: none";
    if (stats.count > 0) {
      std::snprintf(tau_text, sizeof tau_text, "tau min %.4g mean %.4g p50 %.4g p95 %.4g max %.4g", stats.min,
                    stats.mean, stats.p50, stats.p95, stats.max);
    }
    std::cout << "labeled " << samples << " samples from " << runs.size() << " run(s) into " << out_dir << "; "
              << dropped.total() << " of " << grid << " grid times dropped (in_gap " << dropped.in_gap
              << ", history_before_segment_start " << dropped.history_before_segment_start
              << ", horizon_past_segment_end " << dropped.horizon_past_segment_end << ", no_image "
              << dropped.no_image << ", no_history_image " << dropped.no_history_image << "); " << tau_text << "\n";
  });
}
