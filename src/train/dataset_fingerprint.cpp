#include "mepnav/train/dataset_fingerprint.hpp"

#include <cstdint>
#include <cstdio>
#include <cstring>
#include <vector>

namespace mepnav::train {

namespace {

// 64-bit multiply-xorshift over 8-byte words (the tail zero-padded), seeded with the length, so that
// moving bytes between fields changes the value.
class Hasher {
 public:
  void bytes(const void* data, std::size_t size) {
    const auto* p = static_cast<const unsigned char*>(data);
    word(size);
    std::size_t i = 0;
    for (; i + 8 <= size; i += 8) {
      std::uint64_t w;
      std::memcpy(&w, p + i, 8);
      word(w);
    }
    if (i < size) {
      std::uint64_t w = 0;
      std::memcpy(&w, p + i, size - i);
      word(w);
    }
  }
  template <class T> void value(const T& v) { bytes(&v, sizeof v); }
  std::uint64_t digest() const {
    std::uint64_t h = h_;
    h ^= h >> 31;
    h *= 0x7fb5d329728ea185ull;
    h ^= h >> 27;
    return h;
  }

 private:
  void word(std::uint64_t w) {
    h_ ^= w + 0x9e3779b97f4a7c15ull + (h_ << 6) + (h_ >> 2);
    h_ *= 0xff51afd7ed558ccdull;
    h_ ^= h_ >> 33;
  }
  std::uint64_t h_ = 0xcbf29ce484222325ull;
};

}  // namespace

std::string dataset_fingerprint(const Dataset& data) {
  const std::size_t frame_bytes = 3 * static_cast<std::size_t>(data.rows()) * static_cast<std::size_t>(data.cols());
  // Each distinct image once (samples share frames), then samples refer to them by hash.
  std::vector<std::uint64_t> image_hash(data.image_count(), 0);
  std::vector<char> done(data.image_count(), 0);
  for (std::size_t i = 0; i < data.size(); ++i)
    for (int f = 0; f < data.history_frames(); ++f) {
      const std::size_t k = data.image_index(i, f);
      if (done[k]) continue;
      Hasher h;
      h.bytes(data.frame(i, f), frame_bytes);
      image_hash[k] = h.digest();
      done[k] = 1;
    }
  Hasher h;
  h.value(data.size());
  h.value(data.horizon());
  h.value(data.history_frames());
  h.value(data.rows());
  h.value(data.cols());
  for (std::size_t i = 0; i < data.size(); ++i) {
    const std::string& run = data.run(i);
    h.bytes(run.data(), run.size());
    h.value(data.segment(i));
    h.value(data.t(i));
    h.value(data.tau(i));
    h.bytes(data.actions(i), 2 * static_cast<std::size_t>(data.horizon()) * sizeof(float));
    for (int f = 0; f < data.history_frames(); ++f) h.value(image_hash[data.image_index(i, f)]);
  }
  char out[17];
  std::snprintf(out, sizeof out, "%016llx", static_cast<unsigned long long>(h.digest()));
  return out;
}

}  // namespace mepnav::train
