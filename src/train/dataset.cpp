#include "mepnav/train/dataset.hpp"

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <exception>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <mutex>
#include <random>
#include <stdexcept>
#include <thread>
#include <tuple>
#include <unordered_map>
#include <utility>

#include "mepnav/config.hpp"
#include "mepnav/error.hpp"
#include "mepnav/io/atomic_file.hpp"
#include "mepnav/io/csv.hpp"
#include "mepnav/io/image_file.hpp"
#include "mepnav/log/run_log.hpp"
#include "mepnav/nn/image_input.hpp"

namespace mepnav::train {


namespace fs = std::filesystem;

DatasetOptions DatasetOptions::from_config(const Config& config) {
  DatasetOptions o;
  o.horizon = config.label.horizon;
  o.history_frames = config.label.history_frames;
  o.rows = config.network.image_rows;
  o.cols = config.network.image_cols;
  o.threads = config.train.threads;
  o.val_block = config.train.val_block;
  o.cache = config.train.image_cache;
  o.require_deviations = config.network.output == NetworkOutput::kPerStep;
  return o;
}

namespace {

void check_options(const DatasetOptions& o) {
  auto bad = [](const std::string& what) { throw Error("dataset options: " + what); };
  if (o.horizon < 1) bad("horizon must be >= 1, got " + std::to_string(o.horizon));
  if (o.history_frames < 1) bad("history_frames must be >= 1, got " + std::to_string(o.history_frames));
  if (o.rows < 1 || o.cols < 1) {
    bad("image size must be positive, got " + std::to_string(o.rows) + " x " + std::to_string(o.cols));
  }
  if (o.threads < 0) bad("threads must be >= 0, got " + std::to_string(o.threads));
  if (!(o.val_block > 0) || !std::isfinite(o.val_block)) bad("val_block must be a finite number > 0");
}

// Counts the columns PREFIX0, PREFIX1, ... that exist without a gap.
int count_indexed_columns(const io::CsvTable& table, const std::string& prefix) {
  int n = 0;
  while (table.has_column(prefix + std::to_string(n))) ++n;
  return n;
}

SourceLocation cell(const io::CsvTable& table, std::size_t r, std::size_t c) {
  return SourceLocation{table.path(), table.line(r), static_cast<int>(c + 1), table.header()[c]};
}

// The network trains in float: a value that is finite in double but not in float would turn into
// an infinity in the batch.
float as_float(const io::CsvTable& table, std::size_t r, std::size_t c) {
  const double v = table.number(r, c);
  if (!(std::abs(v) <= static_cast<double>(std::numeric_limits<float>::max()))) {
    throw Error(cell(table, r, c), "value " + table.text(r, c) + " is outside the range of float");
  }
  return static_cast<float>(v);
}

// ---- on-disk image cache (docs/training.md, "Image cache") ----
//
// DIR/image_cache_<rows>x<cols>.bin holds the preprocessed images that DIR's labels.csv names first:
//   "MEPNAVIC" | u32 version | u32 rows | u32 cols | u64 count                        (header)
//   count x { u32 length | path (length bytes, relative to DIR) | u64 size | i64 mtime }  (index)
//   count x 3 * rows * cols bytes, in index order                                    (pixels)
// in the machine's byte order (little-endian on every machine we build for). An entry is used only if
// the image file's size and modification time (ns) still match; kCacheVersion changes whenever
// preprocess_frame's output would change, so a cache never gives different pixels from a decode.
constexpr char kCacheMagic[8] = {'M', 'E', 'P', 'N', 'A', 'V', 'I', 'C'};
constexpr std::uint32_t kCacheVersion = 1;

struct FileStamp {
  bool ok = false;
  std::uint64_t size = 0;
  std::int64_t mtime = 0;
};

FileStamp stamp_of(const std::string& path) {
  FileStamp st;
  std::error_code ec;
  const auto size = fs::file_size(path, ec);
  if (ec) return st;
  const auto time = fs::last_write_time(path, ec);
  if (ec) return st;
  st.ok = true;
  st.size = static_cast<std::uint64_t>(size);
  st.mtime = static_cast<std::int64_t>(
      std::chrono::duration_cast<std::chrono::nanoseconds>(time.time_since_epoch()).count());
  return st;
}

fs::path cache_path(const std::string& dir, int rows, int cols) {
  return fs::path(dir) / ("image_cache_" + std::to_string(rows) + "x" + std::to_string(cols) + ".bin");
}

// The image's path as stored in DIR's cache: relative to DIR, so that moving a dataset together with
// its runs keeps the cache valid.
std::string cache_key(const std::string& dir, const std::string& absolute_image) {
  std::error_code ec;
  fs::path base = fs::absolute(dir, ec).lexically_normal();
  if (!base.has_filename()) base = base.parent_path();  // "ds/" -> "ds"
  const fs::path rel = fs::path(absolute_image).lexically_relative(base);
  return rel.empty() ? absolute_image : rel.string();
}

template <class T> bool read_pod(std::istream& in, T& value) {
  return static_cast<bool>(in.read(reinterpret_cast<char*>(&value), sizeof value));
}
template <class T> void write_pod(std::ostream& out, const T& value) {
  out.write(reinterpret_cast<const char*>(&value), sizeof value);
}

// Copies every still-valid cached image of `members` into pixels and marks it in `have`. Returns true
// when the cache holds exactly the members, all valid (nothing to rewrite).
bool read_cache(const std::string& dir, int rows, int cols, const std::vector<std::size_t>& members,
                const std::vector<std::string>& paths, const std::vector<FileStamp>& stamps, std::uint8_t* pixels,
                std::vector<char>& have, LoadReport& report) {
  const fs::path file = cache_path(dir, rows, cols);
  std::error_code ec;
  if (!fs::exists(file, ec)) return false;
  std::ifstream in(file, std::ios::binary);
  auto ignored = [&](const std::string& why) {
    report.warnings.push_back(file.string() + ": " + why + "; ignored, the images are decoded again");
    return false;
  };
  if (!in) return ignored("cannot open");
  char magic[8];
  std::uint32_t version = 0, cache_rows = 0, cache_cols = 0;
  std::uint64_t count = 0;
  if (!in.read(magic, 8) || !std::equal(magic, magic + 8, kCacheMagic) || !read_pod(in, version) ||
      !read_pod(in, cache_rows) || !read_pod(in, cache_cols) || !read_pod(in, count)) {
    return ignored("not an image cache");
  }
  if (version != kCacheVersion) return ignored("cache version " + std::to_string(version) + ", expected " +
                                               std::to_string(kCacheVersion));
  if (cache_rows != static_cast<std::uint32_t>(rows) || cache_cols != static_cast<std::uint32_t>(cols)) {
    return ignored("wrong image size");
  }
  const std::uint64_t file_size = fs::file_size(file, ec);
  const std::size_t bytes = 3 * static_cast<std::size_t>(rows) * static_cast<std::size_t>(cols);
  if (ec || count > file_size / bytes) return ignored("truncated");
  struct Entry {
    std::uint64_t size;
    std::int64_t mtime;
    std::uint64_t slot;
  };
  std::unordered_map<std::string, Entry> index;
  index.reserve(static_cast<std::size_t>(count));
  for (std::uint64_t k = 0; k < count; ++k) {
    std::uint32_t length = 0;
    Entry e{0, 0, k};
    if (!read_pod(in, length) || length > 65536) return ignored("corrupt index");
    std::string key(length, '\0');
    if (!in.read(key.data(), length) || !read_pod(in, e.size) || !read_pod(in, e.mtime)) return ignored("corrupt index");
    index.emplace(std::move(key), e);
  }
  const std::uint64_t data_start = static_cast<std::uint64_t>(in.tellg());
  if (file_size != data_start + count * bytes) return ignored("truncated");
  std::size_t hits = 0;
  for (std::size_t i : members) {
    if (!stamps[i].ok) continue;
    const auto it = index.find(cache_key(dir, paths[i]));
    if (it == index.end() || it->second.size != stamps[i].size || it->second.mtime != stamps[i].mtime) continue;
    in.seekg(static_cast<std::streamoff>(data_start + it->second.slot * bytes));
    if (!in.read(reinterpret_cast<char*>(pixels + i * bytes), static_cast<std::streamsize>(bytes))) {
      return ignored("read error");  // the images marked so far are complete; the rest are decoded
    }
    have[i] = 1;
    ++hits;
  }
  report.cache_hits += hits;
  return hits == members.size() && count == members.size();
}

bool write_cache(const std::string& dir, int rows, int cols, const std::vector<std::size_t>& members,
                 const std::vector<std::string>& paths, const std::vector<FileStamp>& stamps,
                 const std::uint8_t* pixels, LoadReport& report) {
  const fs::path file = cache_path(dir, rows, cols);
  const std::size_t bytes = 3 * static_cast<std::size_t>(rows) * static_cast<std::size_t>(cols);
  std::vector<std::size_t> kept;
  for (std::size_t i : members) if (stamps[i].ok) kept.push_back(i);
  try {
    io::write_file_atomically(
        file,
        [&](std::ostream& out) {
          out.write(kCacheMagic, 8);
          write_pod(out, kCacheVersion);
          write_pod(out, static_cast<std::uint32_t>(rows));
          write_pod(out, static_cast<std::uint32_t>(cols));
          write_pod(out, static_cast<std::uint64_t>(kept.size()));
          for (std::size_t i : kept) {
            const std::string key = cache_key(dir, paths[i]);
            write_pod(out, static_cast<std::uint32_t>(key.size()));
            out.write(key.data(), static_cast<std::streamsize>(key.size()));
            write_pod(out, stamps[i].size);
            write_pod(out, stamps[i].mtime);
          }
          for (std::size_t i : kept) {
            out.write(reinterpret_cast<const char*>(pixels + i * bytes), static_cast<std::streamsize>(bytes));
          }
        },
        true);
  } catch (const Error& e) {
    report.warnings.push_back(std::string("cannot write the image cache: ") + e.what());
    return false;
  }
  return true;
}

}  // namespace

Dataset Dataset::load(const std::vector<std::string>& directories, const Config& config,
                      const LoadProgress& progress) {
  return load(directories, DatasetOptions::from_config(config), progress);
}

Dataset Dataset::load(const std::vector<std::string>& directories, const DatasetOptions& options,
                      const LoadProgress& progress) {
  check_options(options);
  if (directories.empty()) throw Error("no dataset directory given");

  Dataset d;
  d.horizon_ = options.horizon;
  d.history_frames_ = options.history_frames;
  d.rows_ = options.rows;
  d.cols_ = options.cols;
  d.val_block_ = options.val_block;
  const int H = options.horizon;
  const int F = options.history_frames;

  std::unordered_map<std::string, int> run_ids;
  std::unordered_map<std::string, std::uint32_t> image_ids;  // normalised absolute path -> index
  std::vector<SourceLocation> first_reference;                // per image: the cell that first names it
  std::vector<int> image_source;                              // per image: the directory that first names it
  std::vector<std::string> image_text;                        // per image: the path as written

  for (std::size_t s = 0; s < directories.size(); ++s) {
    const std::string& dir = directories[s];
    std::error_code ec;
    if (!fs::is_directory(dir, ec)) throw Error({dir}, "dataset directory not found");
    const fs::path dir_path(dir);
    const std::string labels = (dir_path / "labels.csv").string();
    if (!fs::exists(labels, ec)) {
      throw Error({labels}, "missing labels.csv (expected a directory written by mepnav-label)");
    }
    const io::CsvTable table = io::CsvTable::read(labels);
    if (table.rows() == 0) throw Error({labels}, "empty dataset: labels.csv has a header but no samples");

    const std::size_t c_run = table.column("run");
    const std::size_t c_segment = table.column("segment");
    const std::size_t c_t = table.column("t");
    const std::size_t c_tau = table.column("tau");
    // The realized start state is not trained on, but a NaN or junk there means a broken file.
    std::vector<std::size_t> c_state;
    for (const char* name : {"x0", "y0", "yaw0"})
      if (table.has_column(name)) c_state.push_back(table.column(name));
    // Executed samples are unique per (run, segment, t) (a run's segments never overlap in time);
    // counterfactual rows (source=counterfactual) share their executed sibling's by design.
    const bool has_source = table.has_column("source");
    const std::size_t c_source = has_source ? table.column("source") : 0;
    std::map<std::tuple<std::string, double, double>, int> executed_lines;
    const int h = count_indexed_columns(table, "v_");
    if (h == 0) table.column("v_0");  // throws "missing column"
    if (h != H) {
      throw Error({labels, 1},
                  "horizon differs: labels.csv has " + std::to_string(h) + " action steps (v_0..v_" +
                      std::to_string(h - 1) + ") but the configuration's label.horizon is " + std::to_string(H));
    }
    const int m = count_indexed_columns(table, "image_");
    if (m == 0) table.column("image_0");
    if (m != F) {
      throw Error({labels, 1},
                  "history differs: labels.csv has " + std::to_string(m) + " images per sample (image_0..image_" +
                      std::to_string(m - 1) + ") but the configuration's label.history_frames is " +
                      std::to_string(F));
    }
    std::vector<std::size_t> c_v(H), c_omega(H), c_image(F);
    for (int k = 0; k < H; ++k) {
      c_v[k] = table.column("v_" + std::to_string(k));
      c_omega[k] = table.column("omega_" + std::to_string(k));
    }
    for (int f = 0; f < F; ++f) c_image[f] = table.column("image_" + std::to_string(f));
    // Per-step deviations e_1..e_H (docs/data-format.md): optional unless a per_step network trains.
    int ne = 0;
    while (table.has_column("e_" + std::to_string(ne + 1))) ++ne;
    if (ne == 0 && options.require_deviations) {
      throw Error(SourceLocation{labels, 1, 0, "e_1"},
                  "missing column: network.output per_step trains on the per-step deviations e_1..e_" +
                      std::to_string(H) + " (labels.csv from an older mepnav-label has none; label the runs again)");
    }
    if (ne != 0 && ne != H) {
      throw Error({labels, 1},
                  "horizon differs: labels.csv has " + std::to_string(ne) + " per-step deviations (e_1..e_" +
                      std::to_string(ne) + ") but the configuration's label.horizon is " + std::to_string(H));
    }
    std::vector<std::size_t> c_e(static_cast<std::size_t>(ne));
    for (int j = 0; j < ne; ++j) c_e[static_cast<std::size_t>(j)] = table.column("e_" + std::to_string(j + 1));
    if (ne == 0 && d.without_deviations_.empty()) d.without_deviations_ = labels;

    for (std::size_t r = 0; r < table.rows(); ++r) {
      const std::string& run = table.text(r, c_run);
      if (run.empty()) throw Error(cell(table, r, c_run), "empty run id");
      const double segment = table.number(r, c_segment);
      if (segment < 0 || segment != std::floor(segment) || segment > std::numeric_limits<int>::max()) {
        throw Error(cell(table, r, c_segment),
                    "expected a non-negative integer, got '" + table.text(r, c_segment) + "'");
      }
      const double t = table.number(r, c_t);
      // The run logs' limit (kMaxTimestampSeconds, log/run_log.hpp): a labels.csv t is seconds since
      // the run's first stamp or since 1970, so it is below 1e11 s (the year 5138). Beyond it the
      // split's block index floor(t / val_block) does not fit an integer (found by fuzz_labels).
      if (!(std::abs(t) < kMaxTimestampSeconds))
        throw Error(cell(table, r, c_t), "t = " + table.text(r, c_t) + " s is not below the limit of 1e11 s (the year 5138)");
      const double tau = as_float(table, r, c_tau);
      if (tau < 0) throw Error(cell(table, r, c_tau), "tau is a norm and must be >= 0, got " + table.text(r, c_tau));
      for (std::size_t c : c_state) (void)table.number(r, c);  // throws naming the cell
      if (!has_source || table.text(r, c_source) != "counterfactual") {
        const auto [it, fresh] = executed_lines.emplace(std::make_tuple(run, segment, t), table.line(r));
        if (!fresh)
          throw Error(cell(table, r, c_t), "duplicate sample: run '" + run + "' at t = " + table.text(r, c_t) +
                                               " already on line " + std::to_string(it->second));
      }

      auto [run_it, new_run] = run_ids.emplace(run, static_cast<int>(d.run_names_.size()));
      if (new_run) d.run_names_.push_back(run);
      d.run_.push_back(run_it->second);
      d.segment_.push_back(static_cast<int>(segment));
      d.t_.push_back(t);
      d.tau_.push_back(static_cast<float>(tau));
      d.source_.push_back(static_cast<int>(s));
      d.line_.push_back(table.line(r));
      for (int k = 0; k < H; ++k) {
        d.actions_.push_back(as_float(table, r, c_v[k]));
        d.actions_.push_back(as_float(table, r, c_omega[k]));
      }
      if (ne > 0) {
        double largest = 0.0;
        std::size_t c_largest = c_e[0];
        for (int j = 0; j < ne; ++j) {
          const std::size_t c = c_e[static_cast<std::size_t>(j)];
          const double e = as_float(table, r, c);
          if (e < 0) throw Error(cell(table, r, c), "a deviation is a norm and must be >= 0, got " + table.text(r, c));
          if (e > largest) {
            largest = e;
            c_largest = c;
          }
          d.deviations_.push_back(static_cast<float>(e));
        }
        // Eq. 1: tau is the largest per-step deviation (the labeler writes the same doubles; the
        // tolerance only allows for a writer that prints fewer digits).
        if (std::abs(largest - tau) > 1e-6 * std::max(1.0, tau)) {
          throw Error(cell(table, r, c_tau), "tau " + table.text(r, c_tau) + " is not the largest of e_1..e_" +
                                                 std::to_string(H) + " (" + table.header()[c_largest] + " = " +
                                                 table.text(r, c_largest) + "), as paper Eq. 1 defines it");
        }
      } else {
        d.deviations_.insert(d.deviations_.end(), static_cast<std::size_t>(H), std::numeric_limits<float>::quiet_NaN());
      }
      std::uint8_t counterfactual = 0;
      if (has_source) {
        const std::string& src = table.text(r, c_source);
        if (src == "counterfactual") counterfactual = 1;
        else if (src != "executed")
          throw Error(cell(table, r, c_source), "expected 'executed' or 'counterfactual', got '" + src + "'");
      }
      d.counterfactual_.push_back(counterfactual);
      for (int f = 0; f < F; ++f) {
        const std::string& text = table.text(r, c_image[f]);
        if (text.empty()) throw Error(cell(table, r, c_image[f]), "empty image path");
        fs::path p(text);
        if (p.is_relative()) p = dir_path / p;
        // One key per file however it is spelled (a/./b.png, a/../a/b.png, relative or absolute).
        fs::path absolute = fs::absolute(p, ec);
        if (ec) absolute = p;
        const std::string key = absolute.lexically_normal().string();
        auto [it, inserted] = image_ids.emplace(key, static_cast<std::uint32_t>(d.image_paths_.size()));
        if (inserted) {
          if (d.image_paths_.size() >= std::numeric_limits<std::uint32_t>::max()) {
            throw Error(cell(table, r, c_image[f]), "too many distinct images");
          }
          d.image_paths_.push_back(key);
          first_reference.push_back(cell(table, r, c_image[f]));
          image_source.push_back(static_cast<int>(s));
          image_text.push_back(text);
        }
        d.image_.push_back(it->second);
      }
    }
  }

  // ---- decode every distinct image once, in parallel ----
  // Each image has its own slot in pixels_, so the result does not depend on which thread decodes
  // what. On failure the LOWEST failing index is reported: an index is skipped only if it is above a
  // failure already seen, so every index below the final first_failed has been tried.
  const std::size_t n = d.image_paths_.size();
  const std::size_t bytes = d.frame_bytes();
  try {
    d.pixels_.assign(n * bytes, 0);
  } catch (const std::bad_alloc&) {
    throw Error("not enough memory to hold the decoded images: " + std::to_string(n) + " images of 3 x " +
                std::to_string(d.rows_) + " x " + std::to_string(d.cols_) + " bytes = " +
                std::to_string(static_cast<double>(n * bytes) / 1e9) + " GB");
  }
  d.report_.images = n;

  // ---- the on-disk cache: take what is still valid ----
  std::vector<std::vector<std::size_t>> members(directories.size());  // images of each directory
  for (std::size_t i = 0; i < n; ++i) members[static_cast<std::size_t>(image_source[i])].push_back(i);
  std::vector<FileStamp> stamps(n);
  std::vector<char> have(n, 0);
  std::vector<char> cache_complete(directories.size(), 0);
  if (options.cache) {
    for (std::size_t i = 0; i < n; ++i) stamps[i] = stamp_of(d.image_paths_[i]);
    for (std::size_t s = 0; s < directories.size(); ++s) {
      cache_complete[s] = read_cache(directories[s], d.rows_, d.cols_, members[s], d.image_paths_, stamps,
                                     d.pixels_.data(), have, d.report_);
    }
  }
  std::vector<std::string> failure(n);
  std::atomic<std::size_t> next{0}, done{d.report_.cache_hits}, first_failed{n};
  std::atomic<bool> abort{false};
  unsigned threads = options.threads > 0 ? static_cast<unsigned>(options.threads) : std::thread::hardware_concurrency();
  threads = std::max(1u, std::min<unsigned>(threads, static_cast<unsigned>(std::max<std::size_t>(n, 1))));

  std::mutex mutex;
  std::condition_variable finished_cv;
  unsigned finished = 0;
  auto worker = [&] {
    while (!abort.load(std::memory_order_relaxed)) {
      const std::size_t i = next.fetch_add(1);
      if (i >= n) break;
      if (!have[i] && i < first_failed.load()) {
        std::string reason;
        try {
          const std::string& path = d.image_paths_[i];
          std::error_code ec;
          if (!fs::is_regular_file(path, ec)) {
            reason = "file not found";
          } else {
            const cv::Mat image = io::read_image_file(path, cv::IMREAD_COLOR, reason);  // no libpng line
            if (!image.empty()) {
              nn::preprocess_frame(image, d.rows_, d.cols_, d.pixels_.data() + i * bytes);
            }
          }
        } catch (const Error& e) {
          reason = e.message();
        } catch (const std::exception& e) {
          reason = e.what();
        }
        if (!reason.empty()) {
          failure[i] = std::move(reason);
          std::size_t current = first_failed.load();
          while (i < current && !first_failed.compare_exchange_weak(current, i)) {
          }
        }
      }
      done.fetch_add(1);
    }
    std::lock_guard<std::mutex> lock(mutex);
    ++finished;
    finished_cv.notify_all();
  };
  std::vector<std::thread> pool;
  pool.reserve(threads);
  try {
    for (unsigned k = 0; k < threads; ++k) pool.emplace_back(worker);
  } catch (...) {  // std::system_error from a thread that could not start: stop the others cleanly
    abort = true;
    for (auto& t : pool) t.join();
    throw;
  }

  std::exception_ptr progress_error;
  {
    std::unique_lock<std::mutex> lock(mutex);
    while (finished < threads) {
      finished_cv.wait_for(lock, std::chrono::milliseconds(200), [&] { return finished == threads; });
      if (finished < threads && progress && !progress_error) {
        lock.unlock();
        try {
          progress(done.load(), n);
        } catch (...) {
          progress_error = std::current_exception();
          abort = true;
        }
        lock.lock();
      }
    }
  }
  for (auto& t : pool) t.join();
  if (progress_error) std::rethrow_exception(progress_error);
  if (first_failed.load() < n) {
    const std::size_t i = first_failed.load();
    std::string shown = "'" + image_text[i] + "'";
    if (image_text[i] != d.image_paths_[i]) shown += " (" + d.image_paths_[i] + ")";
    throw Error(first_reference[i], "image " + shown + ": " + failure[i]);
  }
  d.report_.decoded = n - d.report_.cache_hits;

  if (options.cache) {
    for (std::size_t s = 0; s < directories.size(); ++s) {
      if (cache_complete[s] || members[s].empty()) continue;
      if (write_cache(directories[s], d.rows_, d.cols_, members[s], d.image_paths_, stamps, d.pixels_.data(),
                      d.report_)) {
        ++d.report_.cache_files_written;
      }
    }
  }
  if (progress) progress(n, n);
  return d;
}

double Dataset::mean_tau(const std::vector<std::size_t>& indices) const {
  if (indices.empty()) return 0.0;
  double sum = 0.0;
  for (std::size_t i : indices) sum += tau_.at(i);
  return sum / static_cast<double>(indices.size());
}

double Dataset::mse_of_constant(const std::vector<std::size_t>& indices, double value) const {
  if (indices.empty()) return 0.0;
  double sum = 0.0;
  for (std::size_t i : indices) {
    const double e = static_cast<double>(tau_.at(i)) - value;
    sum += e * e;
  }
  return sum / static_cast<double>(indices.size());
}

std::size_t Dataset::counterfactual_count() const {
  return static_cast<std::size_t>(std::count(counterfactual_.begin(), counterfactual_.end(), std::uint8_t{1}));
}

std::vector<double> Dataset::mean_deviations(const std::vector<std::size_t>& indices) const {
  std::vector<double> mean(static_cast<std::size_t>(horizon_), 0.0);
  if (indices.empty()) return mean;
  for (std::size_t i : indices)
    for (int j = 0; j < horizon_; ++j) mean[static_cast<std::size_t>(j)] += deviations(i)[j];
  for (double& m : mean) m /= static_cast<double>(indices.size());
  return mean;
}

double Dataset::mse_of_constant_deviations(const std::vector<std::size_t>& indices,
                                           const std::vector<double>& values) const {
  if (indices.empty()) return 0.0;
  double sum = 0.0;
  for (std::size_t i : indices)
    for (int j = 0; j < horizon_; ++j) {
      const double e = static_cast<double>(deviations(i)[j]) - values.at(static_cast<std::size_t>(j));
      sum += e * e;
    }
  return sum / (static_cast<double>(indices.size()) * horizon_);
}

Split Dataset::split(double val_fraction, std::uint64_t seed) const { return split(val_fraction, seed, val_block_); }

Split Dataset::split(double val_fraction, std::uint64_t seed, double block_seconds) const {
  if (!(val_fraction >= 0.0 && val_fraction < 1.0)) {
    throw Error(SourceLocation{"", 0, 0, "train.val_fraction"}, "must be in [0, 1), got " + std::to_string(val_fraction));
  }
  if (!(block_seconds > 0.0) || !std::isfinite(block_seconds)) {
    throw Error(SourceLocation{"", 0, 0, "train.val_block"}, "must be a finite number > 0");
  }
  // Group by (run, segment) in order of first appearance (std::map on the ids, which are assigned in
  // file order), then sort each group by time.
  std::map<std::pair<int, int>, std::vector<std::size_t>> groups;
  for (std::size_t i = 0; i < size(); ++i) groups[{run_[i], segment_[i]}].push_back(i);
  std::vector<std::vector<std::size_t>> blocks;
  for (auto& [key, members] : groups) {
    std::stable_sort(members.begin(), members.end(), [&](std::size_t a, std::size_t b) { return t_[a] < t_[b]; });
    const double t_first = t_[members.front()];
    long long current = -1;
    for (std::size_t i : members) {
      // The small epsilon keeps a sample at exactly t_first + j B (up to rounding) in block j.
      // Times are within +-1e11 s (load) and blocks at least 1 ms (val_block), so j < 2e14: exact in
      // double and in range of long long; the clamp keeps that true for any block length.
      const double jd = std::floor((t_[i] - t_first) / block_seconds + 1e-9);
      const long long j = static_cast<long long>(std::min(jd, 9.0e15));
      if (j != current) {
        blocks.emplace_back();
        current = j;
      }
      blocks.back().push_back(i);
    }
  }
  // Fisher-Yates with mt19937_64 (whose output the standard fixes), not std::shuffle (whose algorithm
  // it does not), so a seed means the same split everywhere.
  std::vector<std::size_t> order(blocks.size());
  for (std::size_t k = 0; k < order.size(); ++k) order[k] = k;
  std::mt19937_64 rng(seed);
  for (std::size_t k = order.size(); k > 1; --k) {
    const std::size_t j = static_cast<std::size_t>(rng() % k);
    std::swap(order[k - 1], order[j]);
  }
  const double target = std::round(val_fraction * static_cast<double>(size()));
  std::vector<char> in_validation(blocks.size(), 0);
  double count = 0.0;
  for (std::size_t k : order) {
    const double with = count + static_cast<double>(blocks[k].size());
    if (std::abs(with - target) < std::abs(count - target)) {
      in_validation[k] = 1;
      count = with;
    }
  }
  if (count == 0.0 && val_fraction > 0.0 && blocks.size() >= 2) in_validation[order.front()] = 1;

  Split out;
  out.blocks = blocks.size();
  for (std::size_t k = 0; k < blocks.size(); ++k) {
    auto& side = in_validation[k] ? out.validation : out.train;
    side.insert(side.end(), blocks[k].begin(), blocks[k].end());
    if (in_validation[k]) ++out.validation_blocks;
  }
  std::sort(out.train.begin(), out.train.end());
  std::sort(out.validation.begin(), out.validation.end());
  return out;
}

void Dataset::fill_batch(const std::size_t* indices, int count, Batch& out, const std::uint8_t* mirror,
                         bool share_images) const {
  if (count < 0) throw std::invalid_argument("Dataset::fill_batch: negative count");
  const std::size_t B = static_cast<std::size_t>(count);
  const std::size_t plane = static_cast<std::size_t>(rows_) * static_cast<std::size_t>(cols_);
  const std::size_t per_sample_image = static_cast<std::size_t>(channels()) * plane;
  const std::size_t per_sample_actions = 2 * static_cast<std::size_t>(horizon_);
  out.size = count;
  out.image_count = 0;
  out.image_of_sample.resize(B);
  out.images.resize(B * per_sample_image);
  out.actions.resize(B * per_sample_actions);
  out.tau.resize(B);
  out.deviations.resize(has_deviations() ? B * static_cast<std::size_t>(horizon_) : 0);
  auto flipped = [&](std::size_t b) { return mirror && mirror[b]; };
  for (std::size_t b = 0; b < B; ++b) {
    const std::size_t i = indices[b];
    if (i >= size()) throw std::out_of_range("Dataset::fill_batch: sample index " + std::to_string(i) + " >= size()");
    // An earlier sample of this batch with the same frames and flip already holds the history (a
    // linear search: a chunk has 16 samples).
    int shared = -1;
    if (share_images) {
      for (std::size_t e = 0; e < b && shared < 0; ++e) {
        if (flipped(e) != flipped(b)) continue;
        bool same = true;
        for (int f = 0; f < history_frames_ && same; ++f) same = image_index(indices[e], f) == image_index(i, f);
        if (same) shared = out.image_of_sample[e];
      }
    }
    if (shared >= 0) {
      out.image_of_sample[b] = shared;
    } else {
      const std::size_t u = static_cast<std::size_t>(out.image_count++);
      out.image_of_sample[b] = static_cast<int>(u);
      // Frames are stacked along channels, so each frame is its own 3-channel slice of the history.
      for (int f = 0; f < history_frames_; ++f) {
        const std::uint8_t* src = frame(i, f);
        nn::frames_to_input(&src, 1, rows_, cols_, out.images.data() + u * per_sample_image + 3 * f * plane);
      }
      if (flipped(b)) {
        // Left-right mirror: a turn to the left in the mirrored image is a turn to the right in the
        // original, so omega changes sign (below); distances (tau, e_t) do not change.
        float* img = out.images.data() + u * per_sample_image;
        for (std::size_t r = 0; r < per_sample_image; r += static_cast<std::size_t>(cols_))
          std::reverse(img + r, img + r + static_cast<std::size_t>(cols_));
      }
    }
    std::copy_n(actions(i), per_sample_actions, out.actions.data() + b * per_sample_actions);
    if (flipped(b)) {
      float* a = out.actions.data() + b * per_sample_actions;
      for (int t = 0; t < horizon_; ++t) a[2 * t + 1] = -a[2 * t + 1];
    }
    out.tau[b] = tau_[i];
    if (has_deviations()) std::copy_n(deviations(i), horizon_, out.deviations.data() + b * horizon_);
  }
}

}  // namespace mepnav::train
