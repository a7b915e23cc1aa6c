// mepnav.yaml (docs/configuration.md): parse_config, and what it accepts must validate and survive
// a to_yaml / parse_config round trip.
#include <cstdint>
#include <cstdlib>
#include <string>

#include "mepnav/config.hpp"
#include "mepnav/error.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  mepnav::Config config;
  try {
    config = mepnav::parse_config(text, "mepnav.yaml");
  } catch (const mepnav::Error&) {
    return 0;
  }
  mepnav::validate(config);  // an accepted file is a valid configuration (throws = finding)
  const mepnav::Config again = mepnav::parse_config(mepnav::to_yaml(config), "round-trip.yaml");
  if (mepnav::to_yaml(again) != mepnav::to_yaml(config)) std::abort();
  return 0;
}
