// safetensors reader/writer (F32 only) with full validation; see include/mepnav/nn/safetensors.hpp.
#include "mepnav/nn/safetensors.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "mepnav/error.hpp"
#include "mepnav/io/atomic_file.hpp"
#include "mepnav/nn/layers.hpp"

static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__,
              "safetensors data is little-endian; this reader copies it as is");

namespace mepnav::nn {

namespace {

[[noreturn]] void fail(const std::string& file, const std::string& field, const std::string& message) {
  throw Error(SourceLocation{file, 0, 0, field}, message);
}

std::uint64_t read_u64_le(const std::string& bytes) {
  std::uint64_t n = 0;
  for (int i = 7; i >= 0; --i) n = (n << 8) | static_cast<unsigned char>(bytes[static_cast<std::size_t>(i)]);
  return n;
}

bool is_non_negative_integer(const nlohmann::json& j) {
  return j.is_number_unsigned() || (j.is_number_integer() && j.get<std::int64_t>() >= 0);
}

// A JSON value for a message: at most 120 characters (a shape of a million entries must not become
// a megabyte-long line). The depth limit below keeps dump()'s recursion shallow.
std::string shown(const nlohmann::json& j) {
  std::string text = j.dump();
  if (text.size() > 120) text = text.substr(0, 100) + "... (" + std::to_string(text.size()) + " characters)";
  return text;
}

// The deepest nesting of [ and { outside strings, stopping as soon as it passes limit: nlohmann's
// parser is iterative, but dump() and the destructor of a deep value recurse, and a 100,000-deep
// header overflowed the stack (issue 14, defect 3). Returns the byte offset where the limit was
// passed, or npos.
std::size_t find_excess_depth(const char* text, std::size_t size, int limit) {
  int depth = 0;
  bool in_string = false, escaped = false;
  for (std::size_t i = 0; i < size; ++i) {
    const char c = text[i];
    if (in_string) {
      if (escaped) escaped = false;
      else if (c == '\\') escaped = true;
      else if (c == '"') in_string = false;
      continue;
    }
    if (c == '"') in_string = true;
    else if (c == '[' || c == '{') {
      if (++depth > limit) return i;
    } else if (c == ']' || c == '}') {
      --depth;
    }
  }
  return std::string::npos;
}

}  // namespace

SafetensorsFile parse_safetensors(const std::string& bytes, const std::string& name) {
  if (bytes.size() < 8)
    fail(name, "", "not a safetensors file: " + std::to_string(bytes.size()) +
                       " bytes, fewer than the 8-byte header length");
  const std::uint64_t header_len = read_u64_le(bytes);
  const std::uint64_t available = bytes.size() - 8;
  if (header_len > kSafetensorsMaxHeaderBytes)
    fail(name, "", "header length " + std::to_string(header_len) + " exceeds the limit of " +
                       std::to_string(kSafetensorsMaxHeaderBytes) + " bytes (not a safetensors file?)");
  if (header_len > available)
    fail(name, "", "not a safetensors file: header length " + std::to_string(header_len) + " exceeds the " +
                       std::to_string(available) + " bytes after the length field");
  if (const std::size_t at = find_excess_depth(bytes.data() + 8, static_cast<std::size_t>(header_len),
                                               kSafetensorsMaxJsonDepth);
      at != std::string::npos)
    fail(name, "", "safetensors header nests deeper than the limit of " + std::to_string(kSafetensorsMaxJsonDepth) +
                       " (at header byte " + std::to_string(at) + ")");
  nlohmann::json header;
  try {
    header = nlohmann::json::parse(bytes.begin() + 8, bytes.begin() + 8 + static_cast<std::ptrdiff_t>(header_len));
  } catch (const nlohmann::json::exception& e) {
    fail(name, "", std::string("safetensors header is not valid JSON: ") + e.what());
  }
  if (!header.is_object()) fail(name, "", "safetensors header is not a JSON object");
  const std::uint64_t data_size = available - header_len;
  const char* data = bytes.data() + 8 + header_len;

  SafetensorsFile out;
  struct Span {
    std::uint64_t begin, end;
    std::string name;
  };
  std::vector<Span> spans;
  for (auto it = header.begin(); it != header.end(); ++it) {
    const std::string& key = it.key();
    const nlohmann::json& v = it.value();
    if (key == "__metadata__") {
      if (!v.is_object()) fail(name, "__metadata__", "must be a JSON object of strings");
      for (auto m = v.begin(); m != v.end(); ++m) {
        if (!m.value().is_string()) fail(name, "__metadata__." + m.key(), "value must be a string");
        out.metadata[m.key()] = m.value().get<std::string>();
      }
      out.has_metadata = true;
      continue;
    }
    if (!v.is_object()) fail(name, key, "tensor entry must be a JSON object with dtype, shape and data_offsets");
    for (const char* required : {"dtype", "shape", "data_offsets"})
      if (!v.contains(required)) fail(name, key, std::string("tensor entry has no '") + required + "'");
    if (!v["dtype"].is_string()) fail(name, key, "dtype must be a string");
    const std::string dtype = v["dtype"].get<std::string>();
    if (dtype != "F32") fail(name, key, "dtype '" + dtype + "' is not supported (mepnav reads F32 only)");
    const auto& shape_j = v["shape"];
    if (!shape_j.is_array()) fail(name, key, "shape must be an array of non-negative integers");
    if (shape_j.size() > kSafetensorsMaxRank)
      fail(name, key, "shape has " + std::to_string(shape_j.size()) + " dimensions, beyond the limit of " +
                          std::to_string(kSafetensorsMaxRank));
    SafetensorsTensor t;
    std::uint64_t count = 1;
    for (const auto& d : shape_j) {
      if (!is_non_negative_integer(d)) fail(name, key, "shape must be an array of non-negative integers, got " + shown(shape_j));
      // Each dimension and the running product are checked before multiplying, so neither a
      // dimension >= 2^63 (negative as int64) nor a product that wraps 64 bits gets through.
      const std::uint64_t dim = d.get<std::uint64_t>();
      if (dim > kSafetensorsMaxElements || (dim != 0 && count > kSafetensorsMaxElements / dim))
        fail(name, key, "shape " + shown(shape_j) + " has more than the limit of 2^40 elements");
      t.shape.push_back(static_cast<std::int64_t>(dim));
      count *= dim;
    }
    const auto& off = v["data_offsets"];
    if (!off.is_array() || off.size() != 2 || !is_non_negative_integer(off[0]) || !is_non_negative_integer(off[1]))
      fail(name, key, "data_offsets must be [begin, end] with non-negative integers, got " + shown(off));
    const std::uint64_t begin = off[0].get<std::uint64_t>(), end = off[1].get<std::uint64_t>();
    if (begin > end) fail(name, key, "data_offsets " + shown(off) + " has begin > end");
    if (end > data_size)
      fail(name, key, "data_offsets " + shown(off) + " run past the end of the data (" + std::to_string(data_size) +
                          " bytes; the file is truncated or the offsets are wrong)");
    if (end - begin != 4 * count)
      fail(name, key, "data_offsets " + shown(off) + " span " + std::to_string(end - begin) + " bytes but shape " +
                          shape_to_string(t.shape) + " of F32 needs " + std::to_string(4 * count));
    t.data.resize(count);
    if (count) std::memcpy(t.data.data(), data + begin, 4 * count);
    // A NaN or Inf weight makes every prediction NaN and the Navigator stop forever (defect 7).
    for (std::uint64_t i = 0; i < count; ++i)
      if (!std::isfinite(t.data[i]))
        fail(name, key, "element " + std::to_string(i) + " is " + (std::isnan(t.data[i]) ? "NaN" : "infinite") +
                            "; every value must be finite");
    spans.push_back({begin, end, key});
    out.tensors.emplace(key, std::move(t));
  }
  // Empty tensors occupy no bytes and overlap nothing; among the others, each must start at or after
  // the furthest end so far (comparing neighbours only missed [0,8] and [6,10] around an empty [4,4]).
  spans.erase(std::remove_if(spans.begin(), spans.end(), [](const Span& s) { return s.begin == s.end; }), spans.end());
  std::sort(spans.begin(), spans.end(), [](const Span& a, const Span& b) {
    return a.begin != b.begin ? a.begin < b.begin : a.end < b.end;
  });
  std::size_t furthest = 0;
  for (std::size_t i = 1; i < spans.size(); ++i) {
    if (spans[i].begin < spans[furthest].end)
      fail(name, spans[i].name, "data overlaps tensor '" + spans[furthest].name + "'");
    if (spans[i].end > spans[furthest].end) furthest = i;
  }
  return out;
}

SafetensorsFile read_safetensors(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) fail(path, "", "cannot open weights file");
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) fail(path, "", "read error");
  return parse_safetensors(ss.str(), path);
}

std::string serialize_safetensors(const SafetensorsFile& file) {
  nlohmann::json header = nlohmann::json::object();
  std::uint64_t offset = 0;
  for (const auto& [name, t] : file.tensors) {
    const std::uint64_t bytes = 4 * static_cast<std::uint64_t>(t.data.size());
    header[name] = {{"dtype", "F32"}, {"shape", t.shape}, {"data_offsets", {offset, offset + bytes}}};
    offset += bytes;
  }
  if (file.has_metadata || !file.metadata.empty()) header["__metadata__"] = file.metadata;
  std::string h = header.dump();
  while (h.size() % 8) h += ' ';  // data then starts 8-byte aligned
  std::string out(8, '\0');
  std::uint64_t n = h.size();
  for (int i = 0; i < 8; ++i) out[static_cast<std::size_t>(i)] = static_cast<char>((n >> (8 * i)) & 0xff);
  out += h;
  out.reserve(out.size() + offset);
  for (const auto& [name, t] : file.tensors)
    out.append(reinterpret_cast<const char*>(t.data.data()), 4 * t.data.size());
  return out;
}

void write_safetensors(const std::string& path, const SafetensorsFile& file) {
  io::write_file_atomically(path, serialize_safetensors(file), true);
}

}  // namespace mepnav::nn
