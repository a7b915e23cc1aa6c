// mepnav-calibrate: recorded runs -> a fitted canonical model (model.yaml). docs/calibration.md.
#include <glog/logging.h>

#include <iostream>
#include <set>
#include <string>
#include <vector>

#include "cli_common.hpp"
#include "mepnav/calib/calibrate.hpp"
#include "mepnav/config.hpp"
#include "mepnav/error.hpp"
#include "mepnav/io/atomic_file.hpp"
#include "mepnav/log/run_log.hpp"
#include "mepnav/log/twist_import.hpp"

int main(int argc, char** argv) {
  CLI::App app{"Fit the canonical model's gains, delay and lags to recorded runs (Ceres); writes model.yaml",
               "mepnav-calibrate"};
  std::vector<std::string> logs, twists;
  std::string out, config_path, fit;
  bool quiet = false, drop_duplicates = false;
  app.add_option("--log", logs, "run directory (odometry.csv, commands.csv; images are not read); repeat for several");
  app.add_option("--twist", twists,
                 "COMMANDED.csv,MEASURED.csv: a twist recording (docs/data-format.md, 'Importing twist "
                 "recordings'), the pose integrated from the measured twist; repeat for several");
  app.add_option("--out", out, "model.yaml to write: a model: section for --config, plus an informational fit:")
      ->required();
  app.add_option("--config", config_path,
                 "mepnav.yaml (model: is the starting point and holds the parameters not fitted; label:, calibrate:)");
  app.add_option("--fit", fit, "comma-separated subset of gains,delay,lag (default: calibrate.fit_* of the config)");
  app.add_flag("--quiet", quiet, "no solver progress on stderr");
  app.add_flag("--drop-duplicate-timestamps", drop_duplicates,
               "drop rows whose timestamp repeats the previous row's instead of failing");

  // Ceres logs through glog (e.g. a rank-deficient covariance); the library turns every such case
  // into one mepnav::Error, so Ceres' own log lines would only duplicate it on stderr.
  FLAGS_minloglevel = google::GLOG_FATAL;
  return mepnav::cli::run(app, argc, argv, [&] {
    mepnav::Config config = mepnav::load_config_or_default(config_path);
    if (!fit.empty()) mepnav::calib::parse_fit_list(fit, config.calibrate);
    if (logs.empty() && twists.empty()) throw mepnav::Error("give at least one --log RUN_DIR or --twist CMD,MEAS");

    mepnav::RunLogReadOptions read_options;
    read_options.image_check = mepnav::ImageCheck::kNone;  // calibration never looks at images
    read_options.duplicates =
        drop_duplicates ? mepnav::DuplicateTimestamps::kDropAndCount : mepnav::DuplicateTimestamps::kReject;
    std::vector<mepnav::RunLog> runs;
    std::vector<std::string> names;
    std::set<std::string> seen;
    for (const std::string& dir : logs) {
      if (!seen.insert(dir).second) throw mepnav::Error({dir}, "run given twice");
      if (!quiet) std::cerr << "mepnav-calibrate: reading " << dir << "\n";
      runs.push_back(mepnav::read_run_log(dir, read_options));
      const mepnav::RunLogTime& time = runs.back().time;
      if (!quiet && (time.unit != mepnav::TimeUnit::kSeconds || time.offset_s != 0)) {
        std::cerr << "mepnav-calibrate: " << dir << ": t in " << mepnav::to_string(time.unit) << " ("
                  << (time.unit_declared ? "run.yaml" : "detected") << "), " << time.offset_s << " s subtracted\n";
      }
      if (runs.back().drops.total() > 0) {
        std::cerr << "mepnav-calibrate: " << dir << ": dropped " << runs.back().drops.total()
                  << " rows with duplicate timestamps\n";
      }
      names.push_back(dir);
    }
    for (const std::string& pair : twists) {
      if (!seen.insert(pair).second) throw mepnav::Error({pair}, "run given twice");
      const auto comma = pair.find(',');
      if (comma == std::string::npos || pair.find(',', comma + 1) != std::string::npos)
        throw mepnav::Error({"", 0, 0, "--twist"}, "expected COMMANDED.csv,MEASURED.csv, got '" + pair + "'");
      if (!quiet) std::cerr << "mepnav-calibrate: importing twist recording " << pair << "\n";
      mepnav::TwistImportOptions import;
      import.image_period = 0.0;  // no images needed
      import.write_log = false;
      runs.push_back(mepnav::import_twist_run(pair.substr(0, comma), pair.substr(comma + 1), pair, import));
      names.push_back(pair);
    }

    const mepnav::calib::CalibrationResult result =
        mepnav::calib::calibrate(runs, config, quiet ? nullptr : &std::cerr);
    mepnav::io::write_file_atomically(out, mepnav::calib::calibration_yaml(result, config, names));
    std::cout << mepnav::calib::format_report(result);
    std::cout << "wrote " << out << " (use it with --config " << out << ")\n";
  });
}
