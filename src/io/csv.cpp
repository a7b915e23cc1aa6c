#include "mepnav/io/csv.hpp"

#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <iomanip>
#include <sstream>

#include "mepnav/error.hpp"

namespace mepnav::io {

namespace {

std::string_view trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t' || s.back() == '\r')) s.remove_suffix(1);
  return s;
}

std::vector<std::string> split(std::string_view line) {
  std::vector<std::string> out;
  std::size_t start = 0;
  while (true) {
    const std::size_t comma = line.find(',', start);
    out.emplace_back(trim(line.substr(start, comma == std::string_view::npos ? line.npos : comma - start)));
    if (comma == std::string_view::npos) break;
    start = comma + 1;
  }
  return out;
}

}  // namespace

std::string format_double(double v) {
  char buffer[64];
  const auto result = std::to_chars(buffer, buffer + sizeof buffer, v);
  return std::string(buffer, result.ptr);
}

std::string format_duration(double seconds) {
  if (!std::isfinite(seconds) || seconds < 0) return "?";
  const long s = std::lround(seconds);
  std::ostringstream o;
  if (s >= 3600) o << s / 3600 << "h" << std::setw(2) << std::setfill('0') << (s % 3600) / 60 << "m";
  else if (s >= 60) o << s / 60 << "m" << std::setw(2) << std::setfill('0') << s % 60 << "s";
  else o << s << "s";
  return o.str();
}

bool parse_finite_double(std::string_view text, double& value) {
  text = trim(text);
  if (text.empty() || text.size() > 64) return false;
  char buffer[65];
  text.copy(buffer, text.size());
  buffer[text.size()] = '\0';
  char* end = nullptr;
  errno = 0;
  const double v = std::strtod(buffer, &end);
  if (end != buffer + text.size() || errno == ERANGE || !std::isfinite(v)) return false;
  value = v;
  return true;
}

CsvTable CsvTable::read(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error({path}, "cannot open file (missing or unreadable)");
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) throw Error({path}, "read error");
  return parse(text.str(), path);
}

CsvTable CsvTable::parse(const std::string& text, const std::string& name) {
  CsvTable table;
  table.path_ = name;
  std::istringstream in(text);
  std::string line;
  int line_number = 0;
  bool have_header = false;
  while (std::getline(in, line)) {
    ++line_number;
    std::string_view view = trim(line);
    if (view.empty()) continue;
    if (have_header && view.front() == '#') continue;
    if (view.find('"') != std::string_view::npos) {
      throw Error({name, line_number}, "quoted fields are not supported");
    }
    auto fields = split(view);
    if (!have_header) {
      // A leading '#' on the header line is allowed (ROS-style "#sec,nsec,...").
      if (!fields.empty() && !fields[0].empty() && fields[0][0] == '#') fields[0].erase(0, 1);
      for (std::size_t c = 0; c < fields.size(); ++c) {
        if (fields[c].empty()) {
          throw Error({name, line_number, static_cast<int>(c + 1)}, "empty column name in header");
        }
        if (!table.index_.emplace(fields[c], c).second) {
          throw Error({name, line_number, static_cast<int>(c + 1), fields[c]}, "duplicate column in header");
        }
      }
      table.header_ = std::move(fields);
      have_header = true;
      continue;
    }
    if (fields.size() != table.header_.size()) {
      throw Error({name, line_number},
                  "expected " + std::to_string(table.header_.size()) + " fields as in the header, found " +
                      std::to_string(fields.size()));
    }
    table.rows_.push_back(std::move(fields));
    table.lines_.push_back(line_number);
  }
  if (!have_header) throw Error({name}, "empty file: expected a header line");
  return table;
}

bool CsvTable::has_column(std::string_view name) const { return index_.count(std::string(name)) > 0; }

std::size_t CsvTable::column(std::string_view name) const {
  auto it = index_.find(std::string(name));
  if (it == index_.end()) throw Error({path_, 1, 0, std::string(name)}, "missing column");
  return it->second;
}

double CsvTable::number(std::size_t r, std::size_t c) const {
  double v = 0.0;
  const std::string& field = rows_[r][c];
  if (!parse_finite_double(field, v)) {
    const SourceLocation where{path_, lines_[r], static_cast<int>(c + 1), header_[c]};
    if (field.empty()) throw Error(where, "empty value, expected a number");
    throw Error(where, "expected a finite number, got '" + field + "'");
  }
  return v;
}

std::vector<double> CsvTable::numbers(std::size_t c) const {
  std::vector<double> out(rows_.size());
  for (std::size_t r = 0; r < rows_.size(); ++r) out[r] = number(r, c);
  return out;
}

}  // namespace mepnav::io
