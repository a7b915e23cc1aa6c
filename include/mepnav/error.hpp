// mepnav: the one error type for bad outside data (files, configs, weights, command lines).
#pragma once

#include <stdexcept>
#include <string>

namespace mepnav {

/// Where in an outside file something went wrong. line and column are 1-based; 0 means "not
/// applicable" (a missing file has no line; a CSV row error has a column name but no column number).
struct SourceLocation {
  std::string file;   ///< path as the user gave it
  int line = 0;       ///< 1-based line, 0 when the error is about the whole file
  int column = 0;     ///< 1-based column (YAML) or field index (CSV), 0 when unknown
  std::string field;  ///< the column, key or tensor name, empty when not applicable
};

/// Thrown by every library function that reads outside data. what() is one line:
///   "FILE:LINE:COLUMN: field 'FIELD': MESSAGE"  (parts that do not apply are left out)
/// so a CLI prints it as is and exits non-zero.
class Error : public std::runtime_error {
 public:
  Error(SourceLocation where, const std::string& message)
      : std::runtime_error(format(where, message)), where_(std::move(where)), message_(message) {}
  explicit Error(const std::string& message) : Error(SourceLocation{}, message) {}

  const SourceLocation& where() const noexcept { return where_; }
  /// The message without the location prefix.
  const std::string& message() const noexcept { return message_; }

  static std::string format(const SourceLocation& where, const std::string& message) {
    std::string out;
    if (!where.file.empty()) {
      out += where.file;
      if (where.line > 0) {
        out += ":" + std::to_string(where.line);
        if (where.column > 0) out += ":" + std::to_string(where.column);
      }
      out += ": ";
    }
    if (!where.field.empty()) out += "field '" + where.field + "': ";
    out += message;
    return out;
  }

 private:
  SourceLocation where_;
  std::string message_;
};

}  // namespace mepnav
