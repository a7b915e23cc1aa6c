// A small, strict CSV reader for the run-log and dataset formats (docs/data-format.md).
// Columns are found by header name (order is free, extra columns are ignored); every value that is
// read is checked, and every problem becomes one mepnav::Error naming file, line and column.
#pragma once

#include <cstddef>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

namespace mepnav::io {

/// One CSV file read whole. Fields are split on ',' with surrounding spaces trimmed; quoting is not
/// supported (none of our formats needs it), a '"' in a field is rejected. Blank lines are skipped,
/// lines starting with '#' after the header are comments. CRLF line endings are accepted.
class CsvTable {
 public:
  /// Reads path. Throws mepnav::Error if the file is missing or unreadable, empty, has no header,
  /// has an empty or duplicate header name, or a row whose field count differs from the header's.
  static CsvTable read(const std::string& path);
  /// Parses text as if it were the file `name` (for tests and in-memory data).
  static CsvTable parse(const std::string& text, const std::string& name);

  const std::string& path() const { return path_; }
  const std::vector<std::string>& header() const { return header_; }
  std::size_t rows() const { return rows_.size(); }
  bool has_column(std::string_view name) const;
  /// Index of a column; throws "missing column 'NAME'" (line 1) if absent.
  std::size_t column(std::string_view name) const;
  /// 1-based line number of data row r in the file.
  int line(std::size_t r) const { return lines_[r]; }
  const std::string& text(std::size_t r, std::size_t c) const { return rows_[r][c]; }

  /// The value at row r, column c as a finite double. Throws, naming file, line and column, for an
  /// empty field, a non-numeric field, trailing garbage, NaN, Inf or out-of-range values.
  double number(std::size_t r, std::size_t c) const;
  /// A whole column as finite doubles.
  std::vector<double> numbers(std::size_t c) const;

 private:
  std::string path_;
  std::vector<std::string> header_;
  std::unordered_map<std::string, std::size_t> index_;
  std::vector<std::vector<std::string>> rows_;
  std::vector<int> lines_;
};

/// Parses a finite double from the whole of text; false on anything else (empty, garbage, nan, inf).
bool parse_finite_double(std::string_view text, double& value);

/// The shortest decimal text that parses back to exactly v (std::to_chars): used by every writer of
/// numbers (run logs, labels.csv, weights metadata) and in messages, so values round-trip exactly.
std::string format_double(double v);

/// A duration for progress lines and reports: "45s", "3m07s", "1h12m"; "?" for a negative or
/// non-finite value (an ETA not known yet).
std::string format_duration(double seconds);

}  // namespace mepnav::io
