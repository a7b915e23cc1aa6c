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

// A document marker ("---" or "...") at the start of a line after content begins another document
// (YAML forbids the markers at column 0 inside content). Found by text: yaml-cpp 0.7's LoadAll never
// returns on some malformed inputs (found by fuzz_config), so only YAML::Load, which reads the first
// document, is used. Returns the 1-based line of the second document, or 0.
int second_document_line(const std::string& text) {
  bool content = false, ended = false;
  int line_number = 0;
  std::size_t start = 0;
  while (start <= text.size()) {
    std::size_t end = text.find('\n', start);
    if (end == std::string::npos) end = text.size();
    std::string line = text.substr(start, end - start);
    if (!line.empty() && line.back() == '\r') line.pop_back();
    ++line_number;
    auto marker = [&](const char* m) {
      return line.compare(0, 3, m) == 0 && (line.size() == 3 || line[3] == ' ' || line[3] == '\t');
    };
    const std::size_t first = line.find_first_not_of(" \t");
    const bool blank = first == std::string::npos || line[first] == '#';
    if (marker("---")) {
      if (content || ended) return line_number;
      content = line.find_first_not_of(" \t", 3) != std::string::npos && line[line.find_first_not_of(" \t", 3)] != '#';
    } else if (marker("...")) {
      ended = true;
    } else if (!blank && !(line[0] == '%' && !content)) {
      if (ended) return line_number;
      content = true;
    }
    start = end + 1;
  }
  return 0;
}

}  // namespace

YAML::Node load_yaml(const std::string& text, const std::string& file) {
  if (const int line = second_document_line(text))
    throw Error({file, line, 1}, "a second YAML document; the file must hold exactly one");
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    throw Error(yaml_location(file, e.mark), "YAML syntax error: " + e.msg);
  }
  check_unique_keys(root, file);
  return root;
}

}  // namespace mepnav::io
