// A tiny network configuration for fast tests of ModelErrorNet, the trainer and the CLIs.
#pragma once

#include "mepnav/config.hpp"

namespace mepnav::test {

/// 12 x 16 images, two convolutions, every width a few units, horizon 4: a few hundred parameters.
inline Config tiny_network_config() {
  Config c;
  c.network.image_rows = 12;
  c.network.image_cols = 16;
  c.network.conv_channels = {3, 4};
  c.network.conv_kernels = {3, 3};
  c.network.conv_strides = {2, 1};
  c.network.image_fc = 8;
  c.network.image_embedding = 6;
  c.network.init_hidden = 6;
  c.network.action_hidden = 5;
  c.network.action_embedding = 4;
  c.network.lstm_hidden = 3;
  c.network.head_hidden = {5, 4};
  c.label.horizon = 4;
  c.label.history_frames = 2;
  return c;
}

}  // namespace mepnav::test
