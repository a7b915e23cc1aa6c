// A fingerprint of a loaded dataset's contents, for mepnav-train --resume: a checkpoint may only be
// continued on the data it was trained on, and the sample count alone let a dataset with every tau
// changed pass (issue 14, defect 6).
#pragma once

#include <string>

#include "mepnav/train/dataset.hpp"

namespace mepnav::train {

/// 16 hex digits of a 64-bit hash over everything training reads: horizon, history, image size, and
/// per sample in order its run name, segment, t, tau, the H x 2 actions and the preprocessed pixels of
/// its history frames (each distinct image hashed once). Not cryptographic; the same data gives the
/// same value on every little-endian machine. About 1 GB/s.
std::string dataset_fingerprint(const Dataset& data);

}  // namespace mepnav::train
