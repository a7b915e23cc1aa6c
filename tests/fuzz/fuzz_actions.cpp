// The action-sequence CSV of mepnav-predict (docs/network.md): read_action_sequences with H = 3.
#include <cstdint>

#include <Eigen/Core>

#include "fuzz_support.hpp"
#include "mepnav/error.hpp"
#include "mepnav/nn/model_error_net.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const auto path = mepnav::fuzz::scratch_dir("actions") / "actions.csv";
  mepnav::fuzz::write_file(path, std::string(reinterpret_cast<const char*>(data), size));
  try {
    Eigen::ArrayXXf v, omega;
    mepnav::nn::read_action_sequences(path.string(), 3, v, omega);
    if (v.rows() == 0 || !v.allFinite() || !omega.allFinite()) std::abort();
  } catch (const mepnav::Error&) {
  }
  return 0;
}
