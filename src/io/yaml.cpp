#include "mepnav/io/yaml.hpp"

#include <set>
#include <vector>

namespace mepnav::io {

SourceLocation yaml_location(const std::string& file, const YAML::Mark& mark, const std::string& field) {
  return {file, mark.line >= 0 ? mark.line + 1 : 0, mark.column >= 0 ? mark.column + 1 : 0, field};
}

namespace {

// yaml-cpp keeps the first of two equal keys and drops the second without a word, where PyYAML (and
// a reader of the file) takes the last one (issue 14, defect 9). Walks the tree without recursion; an
// alias is walked again wherever it is used, so the walk is bounded (kYamlMaxNodes) against
// "billion laughs" files.
void check_unique_keys(const YAML::Node& root, const std::string& file) {
  std::vector<YAML::Node> stack{root};
  std::size_t visited = 0;
  while (!stack.empty()) {
    const YAML::Node node = stack.back();
    stack.pop_back();
    if (++visited > kYamlMaxNodes)
      throw Error(yaml_location(file, root.Mark()), "more than " + std::to_string(kYamlMaxNodes) +
                                                        " YAML nodes (counting each use of an alias), beyond the limit");
    if (node.IsMap()) {
      std::set<std::string> keys;
      for (const auto& kv : node) {
        if (kv.first.IsScalar() && !keys.insert(kv.first.Scalar()).second)
          throw Error(yaml_location(file, kv.first.Mark(), kv.first.Scalar()),
                      "duplicate key (a mapping must not repeat a key; YAML readers disagree on which value wins)");
        stack.push_back(kv.first);
        stack.push_back(kv.second);
      }
    } else if (node.IsSequence()) {
      for (const auto& item : node) stack.push_back(item);
    }
  }
}

}  // namespace

YAML::Node load_yaml(const std::string& text, const std::string& file) {
  std::vector<YAML::Node> documents;
  try {
    documents = YAML::LoadAll(text);
  } catch (const YAML::Exception& e) {
    throw Error(yaml_location(file, e.mark), "YAML syntax error: " + e.msg);
  }
  if (documents.size() > 1)
    throw Error(yaml_location(file, documents[1].Mark()),
                "a second YAML document (after '---'); the file must hold exactly one");
  if (documents.empty()) return YAML::Node(YAML::NodeType::Null);
  check_unique_keys(documents.front(), file);
  return documents.front();
}

}  // namespace mepnav::io
