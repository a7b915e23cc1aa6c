#include "mepnav/io/yaml.hpp"

namespace mepnav::io {

SourceLocation yaml_location(const std::string& file, const YAML::Mark& mark, const std::string& field) {
  return {file, mark.line >= 0 ? mark.line + 1 : 0, mark.column >= 0 ? mark.column + 1 : 0, field};
}

YAML::Node load_yaml(const std::string& text, const std::string& file) {
  try {
    return YAML::Load(text);
  } catch (const YAML::Exception& e) {
    throw Error(yaml_location(file, e.mark), "YAML syntax error: " + e.msg);
  }
}

}  // namespace mepnav::io
