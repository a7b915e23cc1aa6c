// The YAML side of mepnav::Error: every YAML file the library reads (mepnav.yaml, world files,
// run.yaml) reports syntax errors and bad values through these two helpers, so locations are
// 1-based and formatted the same everywhere.
#pragma once

#include <yaml-cpp/yaml.h>

#include <cstddef>
#include <string>

#include "mepnav/error.hpp"

namespace mepnav::io {

/// yaml-cpp marks are 0-based and -1 when unknown; SourceLocation is 1-based with 0 for unknown.
SourceLocation yaml_location(const std::string& file, const YAML::Mark& mark, const std::string& field = "");

/// Where a node stands in its file (its mark), naming `field`.
inline SourceLocation yaml_location(const std::string& file, const YAML::Node& node, const std::string& field = "") {
  return yaml_location(file, node.Mark(), field);
}

/// Nodes walked by the duplicate-key check, each use of an alias counted again (docs/configuration.md).
inline constexpr std::size_t kYamlMaxNodes = 1000000;

/// The one document of text. mepnav::Error "FILE:LINE:COL: ..." for a syntax error (yaml-cpp also
/// rejects nesting deeper than its depth guard), a second document, a mapping that repeats a key
/// (naming the second occurrence), or more than kYamlMaxNodes nodes. Empty text is a Null node.
YAML::Node load_yaml(const std::string& text, const std::string& file);

}  // namespace mepnav::io
