// Run-log CSVs (docs/data-format.md): odometry.csv, commands.csv, images.csv and run.yaml, separated
// by form feeds in one input, read with read_run_log and checked again with validate_run_log.
#include <cstdint>

#include "fuzz_support.hpp"
#include "mepnav/error.hpp"
#include "mepnav/log/run_log.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  namespace fs = std::filesystem;
  static const fs::path dir = mepnav::fuzz::scratch_dir("run");
  mepnav::fuzz::ensure_png(dir / "images" / "a.png");
  const auto files = mepnav::fuzz::split_files(data, size, 4);
  mepnav::fuzz::write_file(dir / "odometry.csv", files[0]);
  mepnav::fuzz::write_file(dir / "commands.csv", files[1]);
  mepnav::fuzz::write_file(dir / "images.csv", files[2]);
  std::error_code ec;
  if (files[3].empty()) fs::remove(dir / "run.yaml", ec);
  else mepnav::fuzz::write_file(dir / "run.yaml", files[3]);
  for (const auto duplicates : {mepnav::DuplicateTimestamps::kReject, mepnav::DuplicateTimestamps::kDropAndCount}) {
    try {
      mepnav::RunLogReadOptions options;
      options.duplicates = duplicates;
      options.image_check = mepnav::ImageCheck::kSignature;  // the image files are OpenCV's to parse
      const mepnav::RunLog log = mepnav::read_run_log(dir, options);
      mepnav::validate_run_log(log);  // what was read must pass the writer's checks
    } catch (const mepnav::Error&) {
    }
  }
  return 0;
}
