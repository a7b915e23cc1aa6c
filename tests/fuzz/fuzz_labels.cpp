// labels.csv and the image cache of a dataset directory (docs/data-format.md, docs/training.md),
// separated by a form feed, read with Dataset::load (H = 2, two history frames, 8 x 8 images).
#include <cstdint>

#include "fuzz_support.hpp"
#include "mepnav/error.hpp"
#include "mepnav/train/dataset.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  namespace fs = std::filesystem;
  static const fs::path dir = mepnav::fuzz::scratch_dir("dataset");
  mepnav::fuzz::ensure_png(dir / "a.png");
  mepnav::fuzz::ensure_png(dir / "b.png");
  const auto files = mepnav::fuzz::split_files(data, size, 2);
  mepnav::fuzz::write_file(dir / "labels.csv", files[0]);
  std::error_code ec;
  if (files[1].empty()) fs::remove(dir / "image_cache_8x8.bin", ec);
  else mepnav::fuzz::write_file(dir / "image_cache_8x8.bin", files[1]);
  mepnav::train::DatasetOptions options;
  options.horizon = 2;
  options.history_frames = 2;
  options.rows = 8;
  options.cols = 8;
  options.threads = 1;
  options.cache = !files[1].empty();
  try {
    const auto dataset = mepnav::train::Dataset::load({dir.string()}, options);
    (void)dataset.split(0.25, 1);
  } catch (const mepnav::Error&) {
  }
  return 0;
}
