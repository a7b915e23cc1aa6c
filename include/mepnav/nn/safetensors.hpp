// safetensors (https://github.com/huggingface/safetensors, the format PyTorch users save with
// safetensors.torch.save_file): 8-byte little-endian header length N, N bytes of JSON header, raw
// little-endian tensor data. Header: {"NAME": {"dtype": "F32", "shape": [..], "data_offsets": [begin, end]},
// ..., "__metadata__": {"key": "string value", ...}} with offsets relative to the start of the data.
// mepnav reads and writes F32 only. Everything is validated and every problem is reported with the
// file and tensor name (mepnav::Error).
#pragma once

#include <cstddef>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace mepnav::nn {

/// Limits checked before anything is allocated (docs/network.md, "Weights file"). The header limit
/// is the safetensors project's own (100 MB); the depth limit keeps recursion in the JSON library and
/// in messages shallow; 2^40 elements is 4 TiB of F32, far beyond any mepnav network.
inline constexpr std::uint64_t kSafetensorsMaxHeaderBytes = 100000000;
inline constexpr int kSafetensorsMaxJsonDepth = 64;
inline constexpr std::size_t kSafetensorsMaxRank = 64;
inline constexpr std::uint64_t kSafetensorsMaxElements = std::uint64_t{1} << 40;

struct SafetensorsTensor {
  std::vector<std::int64_t> shape;  ///< row-major (last index fastest), as PyTorch
  std::vector<float> data;          ///< product(shape) values
};

struct SafetensorsFile {
  std::map<std::string, SafetensorsTensor> tensors;
  std::map<std::string, std::string> metadata;  ///< __metadata__ (string -> string), empty if absent
  bool has_metadata = false;
};

/// Parses bytes (the whole file). `name` is used in error messages. Checks: file at least 8 bytes,
/// header length within the file, header is a JSON object, every entry has dtype F32 (others are named
/// as unsupported), a shape of non-negative integers, data_offsets [begin, end] with begin <= end <=
/// data size, end - begin = 4 * product(shape), no two tensors overlapping (empty ones overlap nothing),
/// __metadata__ values strings, every value finite (NaN or Inf is named with its tensor and element),
/// and the limits above (header length, nesting depth, rank, elements).
SafetensorsFile parse_safetensors(const std::string& bytes, const std::string& name);
/// Reads and parses a file; a missing or unreadable file is reported as such.
SafetensorsFile read_safetensors(const std::string& path);
/// The file's bytes: tensors in name order, header padded with spaces to a multiple of 8 bytes.
std::string serialize_safetensors(const SafetensorsFile& file);
/// serialize + io::write_file_atomically.
void write_safetensors(const std::string& path, const SafetensorsFile& file);

}  // namespace mepnav::nn
