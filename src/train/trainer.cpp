// Trainer: see include/mepnav/train/trainer.hpp and docs/training.md ("Trainer").
#include "mepnav/train/trainer.hpp"
#include "mepnav/train/dataset_fingerprint.hpp"

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdint>
#include <exception>
#include <filesystem>
#include <functional>
#include <iomanip>
#include <limits>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <ostream>
#include <random>
#include <sstream>
#include <thread>
#include <unordered_map>

#include "mepnav/error.hpp"
#include "mepnav/io/atomic_file.hpp"
#include "mepnav/io/csv.hpp"
#include "mepnav/nn/adam.hpp"
#include "mepnav/nn/loss.hpp"
#include "mepnav/nn/model_error_net.hpp"
#include "mepnav/nn/safetensors.hpp"

namespace mepnav::train {

namespace {

using Net = nn::ModelErrorNet<float>;
using Clock = std::chrono::steady_clock;

struct Worker {
  Net::Workspace ws;
  Batch batch;
  std::vector<float> pred, dtau;
};

/// Sums over one chunk's elements (K = outputs per sample of them per sample).
struct ChunkSums {
  double loss = 0;     ///< sum of the configured loss l(p, y) over the elements
  double se = 0;       ///< sum of (p - y)^2 over the elements
  double tau_se = 0;   ///< sum over samples of (tau~ - tau)^2, tau~ = max_t e~_t for per_step
  ChunkSums& operator+=(const ChunkSums& o) {
    loss += o.loss;
    se += o.se;
    tau_se += o.tau_se;
    return *this;
  }
};

/// The targets of the head outputs of a filled batch: tau (paper, B) or e_1..e_H (per_step, B x H),
/// in the layout of Net::outputs (element b * K + k).
const std::vector<float>& targets(const Net& net, const Batch& batch) {
  return net.per_step() ? batch.deviations : batch.tau;
}

/// Persistent worker threads for the whole training run (the calling thread is worker 0): run(tasks,
/// fn) calls fn(task, worker) once for every task in [0, tasks) on up to `threads` threads and returns
/// when all are done, rethrowing the first exception. Which worker runs which task does not matter to
/// the results: every task writes only its own outputs. Threads are started once, not per batch (a
/// batch runs two parallel phases: the chunks' forward/backward, then Adam over parameter ranges).
class WorkerPool {
 public:
  explicit WorkerPool(int threads) {
    for (int w = 1; w < threads; ++w) threads_.emplace_back([this, w] { loop(w); });
  }
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;
  ~WorkerPool() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      stop_ = true;
    }
    wake_.notify_all();
    for (auto& t : threads_) t.join();
  }
  int size() const { return static_cast<int>(threads_.size()) + 1; }

  template <class F>
  void run(int tasks, F&& fn) {
    if (tasks <= 0) return;
    const std::function<void(int, int)> job = [&fn](int task, int worker) { fn(task, worker); };
    if (threads_.empty() || tasks == 1) {  // nothing to hand out: no wake-up round trip
      for (int c = 0; c < tasks; ++c) job(c, 0);
      return;
    }
    {
      std::lock_guard<std::mutex> lock(mutex_);
      job_ = &job;
      tasks_ = tasks;
      next_ = 0;
      error_ = nullptr;
      busy_ = static_cast<int>(threads_.size());
      ++generation_;
    }
    wake_.notify_all();
    work(0);
    std::unique_lock<std::mutex> lock(mutex_);
    done_.wait(lock, [this] { return busy_ == 0; });
    job_ = nullptr;
    if (error_) std::rethrow_exception(error_);
  }

 private:
  void work(int worker) {
    for (int c; (c = next_.fetch_add(1)) < tasks_;) {
      try {
        (*job_)(c, worker);
      } catch (...) {
        std::lock_guard<std::mutex> lock(mutex_);
        if (!error_) error_ = std::current_exception();
        next_ = tasks_;
      }
    }
  }
  void loop(int worker) {
    std::uint64_t seen = 0;
    for (;;) {
      {
        std::unique_lock<std::mutex> lock(mutex_);
        wake_.wait(lock, [&] { return stop_ || generation_ != seen; });
        if (stop_) return;
        seen = generation_;
      }
      work(worker);
      {
        std::lock_guard<std::mutex> lock(mutex_);
        --busy_;
      }
      done_.notify_one();
    }
  }

  std::vector<std::thread> threads_;
  std::mutex mutex_;
  std::condition_variable wake_, done_;
  const std::function<void(int, int)>* job_ = nullptr;
  std::atomic<int> next_{0};
  int tasks_ = 0, busy_ = 0;
  std::uint64_t generation_ = 0;
  bool stop_ = false;
  std::exception_ptr error_;
};

/// Runs fn(chunk, worker) for every chunk on the pool, worker w using workers[w].
template <class F>
void parallel_chunks(WorkerPool& pool, int chunks, std::vector<Worker>& workers, F&& fn) {
  pool.run(chunks, [&](int c, int w) { fn(c, workers[static_cast<std::size_t>(w)]); });
}

/// Fills w.batch with `count` samples, runs the forward pass into w.pred (tau~) and returns the chunk's
/// sums. With batch_elements > 0 it also writes w.dtau = d(mean loss over batch_elements elements) /
/// d(head outputs), the gradient the backward pass starts from.
ChunkSums forward_chunk(const Net& net, const nn::ElementLoss& loss, const Dataset& data, const std::size_t* indices,
                        int count, Worker& w, int batch_elements, const std::uint8_t* mirror = nullptr,
                        const nn::RankLoss& rank = {}, bool share_images = false) {
  data.fill_batch(indices, count, w.batch, mirror, share_images);
  const int K = net.outputs_per_sample();
  const std::size_t n = static_cast<std::size_t>(count) * static_cast<std::size_t>(K);
  w.pred.resize(static_cast<std::size_t>(count));
  if (batch_elements > 0) w.dtau.resize(n);
  net.forward(w.batch.images.data(), w.batch.image_count, w.batch.image_of_sample.data(), w.batch.actions.data(), count,
              w.ws, w.pred.data());
  const float* out = net.outputs(w.ws).data();
  const std::vector<float>& y = targets(net, w.batch);
  ChunkSums sums;
  for (std::size_t i = 0; i < n; ++i) {
    double grad = 0;
    const double p = static_cast<double>(out[i]);
    sums.loss += loss.value(p, y[i], batch_elements > 0 ? &grad : nullptr);
    const double d = p - y[i];
    sums.se += d * d;
    if (batch_elements > 0) w.dtau[i] = static_cast<float>(grad / batch_elements);
  }
  for (int i = 0; i < count; ++i) {
    const double d = static_cast<double>(w.pred[static_cast<std::size_t>(i)]) - w.batch.tau[static_cast<std::size_t>(i)];
    sums.tau_se += d * d;
  }
  // The within-state ranking term (nn/loss.hpp, RankLoss), training only: every pair of this chunk's
  // samples with the same current image (and the same mirror flip) whose tau differ by more than the
  // margin. It ranks tau~ (= max_t e~_t for per_step: the slope goes to the largest output, the
  // subgradient of the max), and is scaled per sample of the batch, like the element loss per element:
  // the objective is (1 / (B K)) sum l + (rank.weight / B) sum_pairs r.
  if (rank.on() && batch_elements > 0) {
    const double scale = rank.weight / (static_cast<double>(batch_elements) / K);
    auto argmax = [&](int i) {
      const float* o = out + static_cast<std::size_t>(i) * K;
      return static_cast<std::size_t>(i) * K + static_cast<std::size_t>(std::max_element(o, o + K) - o);
    };
    for (int i = 1; i < count; ++i) {
      for (int j = 0; j < i; ++j) {
        if (data.image_index(indices[i], 0) != data.image_index(indices[j], 0)) continue;
        if (mirror && mirror[i] != mirror[j]) continue;
        const double yi = w.batch.tau[static_cast<std::size_t>(i)], yj = w.batch.tau[static_cast<std::size_t>(j)];
        const bool i_high = rank.ranked(yi, yj);
        if (!i_high && !rank.ranked(yj, yi)) continue;
        const int hi = i_high ? i : j, lo = i_high ? j : i;
        double slope = 0;
        const double r = rank.value(w.pred[static_cast<std::size_t>(hi)], w.pred[static_cast<std::size_t>(lo)], &slope);
        sums.loss += rank.weight * r * K;  // the caller divides sums.loss by B K
        w.dtau[argmax(hi)] -= static_cast<float>(scale * slope);
        w.dtau[argmax(lo)] += static_cast<float>(scale * slope);
      }
    }
  }
  return sums;
}

/// Validation figures of the network over `indices` (fixed chunks, reduced in order): the mean loss
/// and MSE per element, and the MSE of tau~ against tau.
struct Evaluation {
  double loss = 0, mse = 0, tau_mse = 0;
};
Evaluation evaluate(const Net& net, const nn::ElementLoss& loss, const Dataset& data,
                    const std::vector<std::size_t>& indices, std::vector<Worker>& workers, WorkerPool& pool,
                    bool share_images) {
  if (indices.empty()) return {};
  const int n = static_cast<int>(indices.size());
  const int chunks = (n + Trainer::kChunk - 1) / Trainer::kChunk;
  std::vector<ChunkSums> sums(static_cast<std::size_t>(chunks));
  parallel_chunks(pool, chunks, workers, [&](int c, Worker& w) {
    const int start = c * Trainer::kChunk, count = std::min(Trainer::kChunk, n - start);
    sums[static_cast<std::size_t>(c)] =
        forward_chunk(net, loss, data, indices.data() + start, count, w, 0, nullptr, {}, share_images);
  });
  ChunkSums total;
  for (const auto& s : sums) total += s;
  const double elements = static_cast<double>(n) * net.outputs_per_sample();
  return {total.loss / elements, total.se / elements, total.tau_se / n};
}

void write_log_csv(const std::filesystem::path& path, const std::vector<EpochRecord>& log) {
  io::write_file_atomically(path, [&](std::ostream& o) {
    o << "epoch,train_loss,validation_loss,seconds,validation_mse,validation_tau_mse\n" << std::setprecision(9);
    for (const auto& r : log)
      o << r.epoch << "," << r.train_loss << "," << r.validation_loss << "," << r.seconds << "," << r.validation_mse
        << "," << r.validation_tau_mse << "\n";
  });
}

/// A plain loss-curve plot: train (blue) and validation (red) MSE against epoch, linear axes.
void write_loss_curve(const std::filesystem::path& path, const std::vector<EpochRecord>& log, int best_epoch) {
  const int W = 640, H = 400, left = 70, right = 20, top = 30, bottom = 50;
  cv::Mat img(H, W, CV_8UC3, cv::Scalar(255, 255, 255));
  double ymax = 0;
  for (const auto& r : log) ymax = std::max({ymax, r.train_loss, r.validation_loss});
  if (!(ymax > 0) || !std::isfinite(ymax)) ymax = 1;
  ymax *= 1.05;
  const int epochs = std::max(2, log.empty() ? 2 : log.back().epoch);
  auto px = [&](double epoch) { return left + static_cast<int>((epoch - 1) / (epochs - 1) * (W - left - right)); };
  auto py = [&](double y) { return H - bottom - static_cast<int>(std::min(y, ymax) / ymax * (H - top - bottom)); };
  const cv::Scalar black(0, 0, 0), grey(200, 200, 200), blue(200, 80, 0), red(0, 0, 220);
  for (int k = 0; k <= 4; ++k) {
    const double y = ymax * k / 4;
    cv::line(img, {left, py(y)}, {W - right, py(y)}, grey, 1);
    std::ostringstream s;
    s << std::setprecision(3) << y;
    cv::putText(img, s.str(), {5, py(y) + 4}, cv::FONT_HERSHEY_SIMPLEX, 0.4, black, 1, cv::LINE_AA);
  }
  cv::line(img, {left, H - bottom}, {W - right, H - bottom}, black, 1);
  cv::line(img, {left, top}, {left, H - bottom}, black, 1);
  const int step = std::max(1, epochs / 10);
  for (int e = 1; e <= epochs; e += step)
    cv::putText(img, std::to_string(e), {px(e) - 4, H - bottom + 16}, cv::FONT_HERSHEY_SIMPLEX, 0.4, black, 1, cv::LINE_AA);
  cv::putText(img, "epoch", {W / 2 - 20, H - 12}, cv::FONT_HERSHEY_SIMPLEX, 0.5, black, 1, cv::LINE_AA);
  cv::putText(img, "MSE (m^2): train (blue), validation (red)", {left, 20}, cv::FONT_HERSHEY_SIMPLEX, 0.5, black, 1,
              cv::LINE_AA);
  for (std::size_t i = 0; i < log.size(); ++i) {
    const cv::Point t(px(log[i].epoch), py(log[i].train_loss)), v(px(log[i].epoch), py(log[i].validation_loss));
    cv::circle(img, t, 3, blue, cv::FILLED, cv::LINE_AA);
    cv::circle(img, v, 3, red, cv::FILLED, cv::LINE_AA);
    if (i > 0) {
      cv::line(img, {px(log[i - 1].epoch), py(log[i - 1].train_loss)}, t, blue, 2, cv::LINE_AA);
      cv::line(img, {px(log[i - 1].epoch), py(log[i - 1].validation_loss)}, v, red, 2, cv::LINE_AA);
    }
    if (log[i].epoch == best_epoch) cv::circle(img, v, 7, red, 1, cv::LINE_AA);
  }
  io::write_image_atomically(path, img);
}

constexpr const char* kCheckpointFormat = "mepnav.trainer_checkpoint";

/// Everything that, with the weights and Adam moments, determines the rest of a run.
struct RunState {
  int epochs_done = 0;
  bool finished = false, plateau_stop = false;
  int best_epoch = 0;
  double best_val = std::numeric_limits<double>::infinity();
  double prev_val = std::numeric_limits<double>::quiet_NaN();
  int plateau = 0;
  std::vector<EpochRecord> log;
};

// "data" is the contents' fingerprint: the count alone let --resume continue on changed data
// (issue 14, defect 6).
nlohmann::json run_identity(const Config& c, const Dataset& data) {
  nlohmann::json id{{"seed", c.train.seed},   {"lr", c.train.lr},         {"batch", c.train.batch},
                    {"epochs", c.train.epochs}, {"patience", c.train.patience}, {"min_delta", c.train.min_delta},
                    {"val_fraction", c.train.val_fraction}, {"samples", data.size()},
                    {"data", dataset_fingerprint(data)}};
  // Only when not the paper's MSE, so that the identity of an MSE run (and its checkpoints) is unchanged.
  if (c.train.loss != TrainLoss::kMse) {
    id["loss"] = to_string(c.train.loss);
    if (c.train.loss == TrainLoss::kWeighted) id["loss_scale"] = c.train.loss_scale;
    if (c.train.loss == TrainLoss::kQuantile) id["quantile"] = c.train.quantile;
  }
  if (c.train.mirror) id["mirror"] = true;  // likewise only when on
  if (c.train.state_group > 0) id["state_group"] = c.train.state_group;  // likewise
  if (c.train.rank_weight > 0) {
    id["rank_weight"] = c.train.rank_weight;
    id["rank_margin"] = c.train.rank_margin;
    id["rank_temperature"] = c.train.rank_temperature;
  }
  return id;
}

/// One tensor of a checkpoint: its shape and a pointer to its data in the trainer's own arrays.
struct TensorView {
  std::vector<std::int64_t> shape;
  const float* data = nullptr;
  std::size_t size = 0;
};

/// Writes a safetensors file (atomically) straight from the views: the same bytes as
/// nn::write_safetensors of a SafetensorsFile holding copies (tensors in name order, header padded to
/// 8 bytes), without first copying the 40 MB of weights, best weights and Adam moments into tensors
/// and then into one string.
void write_safetensors_streamed(const std::string& path, const std::map<std::string, std::string>& metadata,
                                const std::map<std::string, TensorView>& tensors) {
  nlohmann::json header = nlohmann::json::object();
  std::uint64_t offset = 0;
  for (const auto& [name, t] : tensors) {
    const std::uint64_t bytes = 4 * static_cast<std::uint64_t>(t.size);
    header[name] = {{"dtype", "F32"}, {"shape", t.shape}, {"data_offsets", {offset, offset + bytes}}};
    offset += bytes;
  }
  header["__metadata__"] = metadata;
  std::string h = header.dump();
  while (h.size() % 8) h += ' ';
  io::write_file_atomically(path, [&](std::ostream& o) {
    char length[8];
    const std::uint64_t n = h.size();
    for (int i = 0; i < 8; ++i) length[i] = static_cast<char>((n >> (8 * i)) & 0xff);
    o.write(length, 8);
    o.write(h.data(), static_cast<std::streamsize>(h.size()));
    for (const auto& [name, t] : tensors)
      o.write(reinterpret_cast<const char*>(t.data), static_cast<std::streamsize>(4 * t.size));
  }, true);
}

void write_checkpoint(const std::string& path, const Net& net, const std::vector<float>& best, const nn::Adam& adam,
                      const std::mt19937_64& rng, const RunState& st, const nlohmann::json& identity) {
  std::map<std::string, std::string> metadata = nn::weights_metadata(net.shape());
  metadata["format"] = kCheckpointFormat;
  std::map<std::string, TensorView> tensors;
  nlohmann::json steps = nlohmann::json::object();
  for (const auto& p : net.layout().entries()) {
    tensors["weights." + p.name] = {p.shape, net.parameters().data() + p.offset, p.size};
    tensors["best." + p.name] = {p.shape, best.data() + p.offset, p.size};
    auto it = adam.state().find(p.name);
    if (it == adam.state().end()) continue;
    tensors["adam.m." + p.name] = {p.shape, it->second.m.data(), it->second.m.size()};
    tensors["adam.v." + p.name] = {p.shape, it->second.v.data(), it->second.v.size()};
    steps[p.name] = it->second.step;
  }
  std::ostringstream rng_text;
  rng_text << rng;
  nlohmann::json log = nlohmann::json::array();
  for (const auto& r : st.log)
    log.push_back({r.epoch, r.train_loss, r.validation_loss, r.seconds, r.validation_mse, r.validation_tau_mse});
  nlohmann::json state{{"epochs_done", st.epochs_done},
                       {"finished", st.finished},
                       {"plateau_stop", st.plateau_stop},
                       {"best_epoch", st.best_epoch},
                       {"best_val", std::isfinite(st.best_val) ? nlohmann::json(st.best_val) : nlohmann::json()},
                       {"prev_val", std::isfinite(st.prev_val) ? nlohmann::json(st.prev_val) : nlohmann::json()},
                       {"plateau", st.plateau},
                       {"log", log},
                       {"adam_steps", steps},
                       {"rng", rng_text.str()},
                       {"run", identity}};
  metadata["trainer_state"] = state.dump();
  write_safetensors_streamed(path, metadata, tensors);
}

void read_checkpoint(const std::string& path, Net& net, std::vector<float>& best, nn::Adam& adam,
                     std::mt19937_64& rng, RunState& st, const nlohmann::json& identity) {
  if (!std::filesystem::exists(path))
    throw Error(SourceLocation{path, 0, 0, ""}, "--resume: no checkpoint to resume from (it is written after every epoch)");
  const nn::SafetensorsFile f = nn::read_safetensors(path);
  auto meta = [&](const std::string& key) -> const std::string& {
    auto it = f.metadata.find(key);
    if (it == f.metadata.end()) throw Error(SourceLocation{path, 0, 0, "__metadata__." + key}, "missing: not a mepnav trainer checkpoint");
    return it->second;
  };
  if (meta("format") != kCheckpointFormat)
    throw Error(SourceLocation{path, 0, 0, "__metadata__.format"}, "not a mepnav trainer checkpoint");
  for (const auto& [key, value] : nn::weights_metadata(net.shape())) {
    if (key == "format") continue;
    if (meta(key) != value)
      throw Error(SourceLocation{path, 0, 0, "__metadata__." + key},
                  "the checkpoint was written for " + key + " = " + meta(key) + " but the configuration gives " + value);
  }
  nlohmann::json state;
  try {
    state = nlohmann::json::parse(meta("trainer_state"));
    if (state.at("run") != identity)
      throw Error(SourceLocation{path, 0, 0, "__metadata__.trainer_state"},
                  "the checkpoint belongs to another run: " + state.at("run").dump() + ", now " + identity.dump() +
                      " (an exact resume needs the same train: settings and data)");
    nn::assign_parameters(net, path, f, "weights.");
    best.resize(net.parameters().size());
    for (const auto& p : net.layout().entries()) {
      auto b = f.tensors.find("best." + p.name);
      if (b == f.tensors.end() || b->second.data.size() != p.size)
        throw Error(SourceLocation{path, 0, 0, "best." + p.name}, "missing or wrong size");
      std::copy(b->second.data.begin(), b->second.data.end(), best.begin() + static_cast<std::ptrdiff_t>(p.offset));
      if (!state.at("adam_steps").contains(p.name)) continue;
      auto m = f.tensors.find("adam.m." + p.name), v = f.tensors.find("adam.v." + p.name);
      if (m == f.tensors.end() || v == f.tensors.end() || m->second.data.size() != p.size || v->second.data.size() != p.size)
        throw Error(SourceLocation{path, 0, 0, "adam.m." + p.name}, "missing or wrong size");
      auto& s = adam.state()[p.name];
      s.m = m->second.data;
      s.v = v->second.data;
      s.step = state.at("adam_steps").at(p.name).get<std::int64_t>();
    }
    std::istringstream rng_text(state.at("rng").get<std::string>());
    rng_text >> rng;
    if (!rng_text) throw Error(SourceLocation{path, 0, 0, "__metadata__.trainer_state"}, "bad random generator state");
    st.epochs_done = state.at("epochs_done").get<int>();
    st.finished = state.at("finished").get<bool>();
    st.plateau_stop = state.at("plateau_stop").get<bool>();
    st.best_epoch = state.at("best_epoch").get<int>();
    st.best_val = state.at("best_val").is_null() ? std::numeric_limits<double>::infinity() : state.at("best_val").get<double>();
    st.prev_val = state.at("prev_val").is_null() ? std::numeric_limits<double>::quiet_NaN() : state.at("prev_val").get<double>();
    st.plateau = state.at("plateau").get<int>();
    st.log.clear();
    for (const auto& r : state.at("log")) {
      EpochRecord e{r.at(0).get<int>(), r.at(1).get<double>(), r.at(2).get<double>(), r.at(3).get<double>()};
      // Checkpoints written before the per-step outputs hold 4 numbers (an MSE run on tau: all three agree).
      e.validation_mse = r.size() > 4 ? r.at(4).get<double>() : e.validation_loss;
      e.validation_tau_mse = r.size() > 5 ? r.at(5).get<double>() : e.validation_loss;
      st.log.push_back(e);
    }
  } catch (const nlohmann::json::exception& e) {
    throw Error(SourceLocation{path, 0, 0, "__metadata__.trainer_state"}, std::string("malformed: ") + e.what());
  }
}

}  // namespace

Trainer::Trainer(Config config) : config_(std::move(config)) { validate(config_); }

std::string Trainer::checkpoint_path(const std::string& out) { return out + ".checkpoint"; }

TrainResult Trainer::train(const Dataset& data, const TrainRequest& request) const {
  const TrainOptions& tr = config_.train;
  const nn::NetworkShape shape = nn::NetworkShape::from_config(config_);
  if (request.out.empty()) throw Error("no output weights path given");
  if (data.size() == 0) throw Error("empty dataset: no samples to train on");
  if (data.horizon() != shape.horizon)
    throw Error("horizon differs: the dataset has " + std::to_string(data.horizon()) +
                " action steps per sample but the configuration's label.horizon is " + std::to_string(shape.horizon));
  if (data.history_frames() != shape.history_frames)
    throw Error("history differs: the dataset has " + std::to_string(data.history_frames()) +
                " images per sample but the configuration's label.history_frames is " +
                std::to_string(shape.history_frames));
  if (data.rows() != shape.network.image_rows || data.cols() != shape.network.image_cols)
    throw Error("image size differs: the dataset was loaded at " + std::to_string(data.rows()) + " x " +
                std::to_string(data.cols()) + " but network.image_rows x image_cols is " +
                std::to_string(shape.network.image_rows) + " x " + std::to_string(shape.network.image_cols));
  const bool per_step = shape.network.output == NetworkOutput::kPerStep;
  if (per_step && !data.has_deviations())
    throw Error(SourceLocation{data.labels_without_deviations(), 1, 0, "e_1"},
                "missing column: network.output per_step trains on the per-step deviations e_1..e_" +
                    std::to_string(shape.horizon) + " (labels.csv from an older mepnav-label has none; label the runs again)");
  const nn::ElementLoss loss = nn::ElementLoss::from_config(tr);
  const nn::RankLoss rank = nn::RankLoss::from_config(tr);

  const Split split = data.split(tr.val_fraction, tr.seed);
  if (split.train.empty())
    throw Error("the training split is empty (" + std::to_string(data.size()) + " samples, train.val_fraction " +
                std::to_string(tr.val_fraction) + ")");

  Net net(shape);
  nn::Adam adam(nn::AdamOptions{tr.lr});
  std::mt19937_64 rng(tr.seed ^ 0x6a09e667f3bcc908ull);  // shuffling; the initialisation uses the seed itself
  RunState st;
  std::vector<float> best;
  const nlohmann::json identity = run_identity(config_, data);
  const std::string checkpoint = checkpoint_path(request.out);
  if (request.resume) {
    read_checkpoint(checkpoint, net, best, adam, rng, st, identity);
  } else if (!request.init.empty()) {
    nn::load_weights(net, request.init);
  } else {
    net.initialize(tr.seed);
  }
  if (best.empty()) best = net.parameters();

  TrainResult result;
  result.train_samples = split.train.size();
  result.validation_samples = split.validation.size();
  const std::vector<std::size_t>& baseline_set = split.validation.empty() ? split.train : split.validation;
  result.constant_mean_validation_tau_mse = data.mse_of_constant(baseline_set, data.mean_tau(split.train));
  // The baseline in the units of the per-element MSE: per step, the train mean of e_t.
  result.constant_mean_validation_mse =
      per_step ? data.mse_of_constant_deviations(baseline_set, data.mean_deviations(split.train))
               : result.constant_mean_validation_tau_mse;
  result.threads = tr.threads > 0 ? tr.threads : std::max(1, static_cast<int>(std::thread::hardware_concurrency()));

  std::vector<Worker> workers(static_cast<std::size_t>(result.threads));
  WorkerPool pool(result.threads);
  const int batch = tr.batch;
  const int K = net.outputs_per_sample();  // loss elements per sample: 1 (tau) or H (e_1..e_H)
  const int max_chunks = (batch + kChunk - 1) / kChunk;
  const std::size_t P = net.layout().size();
  std::vector<Eigen::VectorXf> grads(static_cast<std::size_t>(max_chunks), Eigen::VectorXf::Zero(static_cast<Eigen::Index>(P)));
  std::vector<ChunkSums> chunk_sums(static_cast<std::size_t>(max_chunks));
  std::vector<const float*> grad_ptrs(static_cast<std::size_t>(max_chunks));
  for (int c = 0; c < max_chunks; ++c) grad_ptrs[static_cast<std::size_t>(c)] = grads[static_cast<std::size_t>(c)].data();
  // Adam runs on the pool over FIXED ranges of the flat parameter array (element-wise, so whichever
  // thread takes which range the bits are the same); 64 K floats per range keeps the per-task
  // overhead negligible.
  constexpr std::size_t kAdamRange = std::size_t{1} << 16;
  const int adam_ranges = static_cast<int>((P + kAdamRange - 1) / kAdamRange);
  const std::filesystem::path out_dir = std::filesystem::absolute(request.out).parent_path();
  std::ostream* log = request.progress;
  if (log)
    *log << "mepnav-train: " << data.size() << " samples (" << split.train.size() << " train, " << split.validation.size()
         << " validation), " << P << " parameters, " << result.threads << " thread(s)"
         << (request.resume ? ", resuming after epoch " + std::to_string(st.epochs_done) : "") << "\n";

  const std::size_t n = split.train.size();
  const int batches = static_cast<int>((n + batch - 1) / batch);
  std::vector<std::size_t> order;
  // train.state_group: the epoch's states' members (each state's in shuffled order), where each group
  // starts in them, and the groups' shuffled order
  std::vector<std::size_t> grouped, group_start, group_members, group_order;
  std::vector<std::uint8_t> mirror_flags;
  // train.rank_weight > 0: the training samples grouped by current image (a state: the executed
  // sequence and its counterfactuals), groups in order of first appearance in the ascending split.
  // train.state_group > 0: the same groups, cut into groups of at most G samples each epoch.
  const int state_group = tr.state_group;
  const bool share_images = state_group > 0;
  std::vector<std::vector<std::size_t>> states;
  if (rank.on() || state_group > 0) {
    std::unordered_map<std::size_t, std::size_t> state_of_image;
    for (std::size_t i : split.train) {
      auto [it, added] = state_of_image.try_emplace(data.image_index(i, 0), states.size());
      if (added) states.emplace_back();
      states[it->second].push_back(i);
    }
    if (log && state_group > 0)
      *log << "mepnav-train: state groups of up to " << state_group << ": " << states.size() << " training states for "
           << split.train.size() << " samples, which share their image branch within a chunk\n";
    if (log && rank.on()) {
      const auto ranked = std::count_if(states.begin(), states.end(), [](const auto& m) { return m.size() > 1; });
      *log << "mepnav-train: ranking loss (weight " << rank.weight << "): " << states.size() << " training states, "
           << ranked << " with more than one sequence\n";
    }
  }
  auto epoch_rate_start = Clock::now();
  std::size_t samples_seen = 0;
  // train.checkpoint_seconds: the 40 MB checkpoint and the PNG are written on a clock, not every
  // epoch; where no checkpoint is written the run's state lives on in memory and the next one (or
  // the last epoch's, or the stop's) carries all of it, so a resume continues exactly either way.
  auto last_checkpoint = Clock::now();
  auto save_state = [&] {
    write_checkpoint(checkpoint, net, best, adam, rng, st, identity);
    write_loss_curve(out_dir / "loss_curve.png", st.log, st.best_epoch);
    last_checkpoint = Clock::now();
  };
  while (!st.finished) {
    const int epoch = st.epochs_done + 1;
    const auto t0 = Clock::now();
    // Fisher-Yates with the trainer's generator, written out so the order is the same with every
    // standard library.
    auto shuffle = [&rng](std::vector<std::size_t>& v) {
      for (std::size_t i = v.size(); i-- > 1;) std::swap(v[i], v[static_cast<std::size_t>(rng() % (i + 1))]);
    };
    if (!rank.on() && state_group == 0) {
      order = split.train;
      shuffle(order);
    } else if (!rank.on()) {
      // State groups: each state's samples shuffled and cut into groups of at most G, the groups
      // shuffled; a group may straddle a chunk boundary (then each chunk runs its history once).
      // From the generator alone, like the plain shuffle, so --resume continues exactly.
      grouped.clear();
      group_start.clear();
      for (const auto& state : states) {
        group_members = state;
        shuffle(group_members);
        for (std::size_t k = 0; k < group_members.size(); k += static_cast<std::size_t>(state_group))
          group_start.push_back(grouped.size() + k);
        grouped.insert(grouped.end(), group_members.begin(), group_members.end());
      }
      group_start.push_back(grouped.size());  // sentinel: group g is [group_start[g], group_start[g + 1])
      group_order.resize(group_start.size() - 1);
      for (std::size_t k = 0; k < group_order.size(); ++k) group_order[k] = k;
      shuffle(group_order);
      order.clear();
      for (std::size_t g : group_order)
        order.insert(order.end(), grouped.begin() + static_cast<std::ptrdiff_t>(group_start[g]),
                     grouped.begin() + static_cast<std::ptrdiff_t>(group_start[g + 1]));
    } else {
      // The states in shuffled order, each state's samples together (in shuffled order), so that the
      // ranking term finds its pairs in the chunks (a state cut by a chunk boundary loses the pairs
      // across it). Each epoch shuffles copies of the ascending states, so the order depends on the
      // generator alone, which the checkpoint keeps: --resume continues exactly.
      std::vector<std::size_t> state_order(states.size());
      for (std::size_t k = 0; k < state_order.size(); ++k) state_order[k] = k;
      shuffle(state_order);
      order.clear();
      std::vector<std::size_t> members;
      for (std::size_t k : state_order) {
        members = states[k];
        shuffle(members);
        order.insert(order.end(), members.begin(), members.end());
      }
    }
    // train.mirror: one coin per position of this epoch's order, drawn after the shuffle from the
    // same generator, so the flips are as reproducible as the order (any thread count, --resume).
    if (tr.mirror) {
      mirror_flags.resize(order.size());
      for (std::size_t i = 0; i < order.size(); i += 64) {
        const std::uint64_t bits = rng();
        for (std::size_t k = 0; k < 64 && i + k < order.size(); ++k) mirror_flags[i + k] = static_cast<std::uint8_t>((bits >> k) & 1u);
      }
    }
    double loss_sum = 0;
    // The epoch's running sums (squared errors per element and of tau~ are reported as the validation
    // figures when there is no validation split).
    ChunkSums epoch_sums;
    auto last_report = Clock::now();
    for (int bi = 0; bi < batches; ++bi) {
      const std::size_t* idx = order.data() + static_cast<std::size_t>(bi) * batch;
      const int B = static_cast<int>(std::min<std::size_t>(batch, n - static_cast<std::size_t>(bi) * batch));
      const int chunks = (B + kChunk - 1) / kChunk;
      parallel_chunks(pool, chunks, workers, [&](int c, Worker& w) {
        const int start = c * kChunk, count = std::min(kChunk, B - start);
        const std::uint8_t* flips =
            tr.mirror ? mirror_flags.data() + static_cast<std::size_t>(bi) * batch + static_cast<std::size_t>(start) : nullptr;
        chunk_sums[static_cast<std::size_t>(c)] = forward_chunk(net, loss, data, idx + start, count, w, B * K, flips, rank, share_images);
        auto& g = grads[static_cast<std::size_t>(c)];
        g.setZero();
        net.backward(w.batch.images.data(), w.dtau.data(), w.ws, g.data());
      });
      // Fixed-order reduction (chunk 0 + chunk 1 + ..., element by element), fused into Adam's update
      // and split over the threads by fixed parameter ranges: the result does not depend on which
      // thread computed which chunk or which range.
      double sse = 0;
      for (int c = 0; c < chunks; ++c) {
        sse += chunk_sums[static_cast<std::size_t>(c)].loss;
        epoch_sums += chunk_sums[static_cast<std::size_t>(c)];
      }
      adam.begin_step(net.layout());
      pool.run(adam_ranges, [&](int r, int) {
        const std::size_t begin = static_cast<std::size_t>(r) * kAdamRange;
        adam.update_range(net.layout(), net.parameters().data(), grad_ptrs.data(), chunks, begin,
                          std::min(P, begin + kAdamRange));
      });
      loss_sum += sse / (B * K);
      samples_seen += static_cast<std::size_t>(B);
      const auto now = Clock::now();
      if (log && (std::chrono::duration<double>(now - last_report).count() >= 1.0 || bi + 1 == batches)) {
        last_report = now;
        const double elapsed = std::chrono::duration<double>(now - epoch_rate_start).count();
        const double rate = elapsed > 0 ? samples_seen / elapsed : 0;
        const double remaining = static_cast<double>(n - std::min(n, static_cast<std::size_t>(bi + 1) * batch)) +
                                 static_cast<double>(tr.epochs - epoch) * n;
        *log << "epoch " << epoch << "/" << tr.epochs << " batch " << bi + 1 << "/" << batches << " loss "
             << std::setprecision(5) << sse / (B * K) << " " << std::setprecision(4) << rate << " samples/s ETA "
             << io::format_duration(rate > 0 ? remaining / rate : -1) << " (if all epochs run)\n";
      }
    }
    EpochRecord rec;
    rec.epoch = epoch;
    rec.train_loss = loss_sum / batches;
    // Validation: the configured loss (best epoch and plateau rule), the per-element MSE and the MSE of
    // tau~ (= max_t e~_t for per_step) against tau, so that both output forms compare on tau.
    // With no validation split (train.val_fraction 0) there is nothing held out to evaluate: the
    // figures are then the epoch's running ones over the training samples, as the train loss is, and
    // no second forward pass over the whole training set is spent on them (about a third more work
    // per epoch, forward and backward counted).
    if (split.validation.empty()) {
      rec.validation_loss = rec.train_loss;
      rec.validation_mse = epoch_sums.se / (static_cast<double>(n) * K);
      rec.validation_tau_mse = epoch_sums.tau_se / static_cast<double>(n);
    } else {
      const Evaluation val = evaluate(net, loss, data, split.validation, workers, pool, share_images);
      rec.validation_loss = val.loss;
      rec.validation_mse = val.mse;
      rec.validation_tau_mse = val.tau_mse;
    }
    rec.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
    st.log.push_back(rec);
    if (rec.validation_loss < st.best_val) {
      st.best_val = rec.validation_loss;
      st.best_epoch = epoch;
      best = net.parameters();
    }
    // Plateau rule (paper: stop when the validation loss no longer changes): |delta| < min_delta for
    // `patience` consecutive epochs.
    if (std::isfinite(st.prev_val) && std::abs(rec.validation_loss - st.prev_val) < tr.min_delta) ++st.plateau;
    else st.plateau = 0;
    st.prev_val = rec.validation_loss;
    st.epochs_done = epoch;
    st.plateau_stop = st.plateau >= tr.patience;
    st.finished = st.plateau_stop || epoch >= tr.epochs;
    const bool saved = st.finished || !(tr.checkpoint_seconds > 0) ||
                       std::chrono::duration<double>(Clock::now() - last_checkpoint).count() >= tr.checkpoint_seconds;
    if (saved) save_state();
    write_log_csv(out_dir / "train_log.csv", st.log);
    if (log) {
      if (!per_step && loss.form == TrainLoss::kMse) {
        *log << "epoch " << epoch << " done: train MSE " << std::setprecision(5) << rec.train_loss << ", validation MSE "
             << rec.validation_loss << " (constant-mean " << result.constant_mean_validation_mse << ")";
      } else {
        const std::string what = std::string(per_step ? "per-step " : "") + to_string(loss.form);
        *log << "epoch " << epoch << " done: train " << what << " " << std::setprecision(5) << rec.train_loss
             << ", validation " << what << " " << rec.validation_loss << ", validation " << (per_step ? "per-step " : "")
             << "MSE " << rec.validation_mse << " (constant-mean " << result.constant_mean_validation_mse << ")";
        if (per_step)
          *log << ", MSE of max_t e~_t vs tau " << rec.validation_tau_mse << " (constant-mean "
               << result.constant_mean_validation_tau_mse << ")";
      }
      *log << ", " << std::setprecision(3) << rec.seconds << " s" << (st.plateau_stop ? ", plateau: stopping" : "") << "\n";
    }
    if (request.after_epoch && !request.after_epoch(rec)) {
      if (!saved) save_state();  // a stopped run can always be resumed from where it stopped
      result.interrupted = true;
      break;
    }
  }

  result.log = st.log;
  result.best_epoch = st.best_epoch;
  result.best_validation_loss = st.best_val;
  result.plateau_stop = st.plateau_stop;
  for (const auto& r : st.log)
    if (r.epoch == st.best_epoch) {
      result.best_validation_mse = r.validation_mse;
      result.best_validation_tau_mse = r.validation_tau_mse;
    }
  if (!result.interrupted) {
    std::copy(best.begin(), best.end(), net.parameters().begin());
    nlohmann::json info{{"epochs_run", st.epochs_done},
                        {"best_epoch", st.best_epoch},
                        {"best_validation_mse", st.best_val},
                        {"constant_mean_validation_mse", result.constant_mean_validation_mse},
                        {"output", to_string(shape.network.output)},
                        {"loss", to_string(loss.form)},
                        {"best_validation_tau_mse", result.best_validation_tau_mse},
                        {"constant_mean_validation_tau_mse", result.constant_mean_validation_tau_mse},
                        {"train_samples", result.train_samples},
                        {"validation_samples", result.validation_samples},
                        {"plateau_stop", st.plateau_stop},
                        {"init", request.init},
                        {"run", identity}};
    nn::save_weights(net, request.out, {{"training", info.dump()}});
  }
  return result;
}

}  // namespace mepnav::train
