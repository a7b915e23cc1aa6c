// Weights files (docs/network.md, "Weights file"): parse_safetensors on the raw bytes (header and
// payload); what it accepts must serialize and parse back to the same tensors.
#include <cstdint>
#include <cstdlib>
#include <string>

#include "mepnav/error.hpp"
#include "mepnav/nn/safetensors.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  mepnav::nn::SafetensorsFile file;
  try {
    file = mepnav::nn::parse_safetensors(bytes, "weights.safetensors");
  } catch (const mepnav::Error&) {
    return 0;
  }
  const auto again = mepnav::nn::parse_safetensors(mepnav::nn::serialize_safetensors(file), "round-trip");
  if (again.tensors.size() != file.tensors.size() || again.metadata != file.metadata) std::abort();
  for (const auto& [name, t] : file.tensors) {
    const auto& u = again.tensors.at(name);
    if (u.shape != t.shape || u.data != t.data) std::abort();
  }
  return 0;
}
