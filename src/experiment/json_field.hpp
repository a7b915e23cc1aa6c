// Reading one field of a JSON document the experiment module wrote (results.json, evaluation.json),
// shared by its readers so that every missing or mistyped field is reported the same way.
#pragma once

#include <string>

#include <nlohmann/json.hpp>

#include "mepnav/error.hpp"

namespace mepnav::experiment::detail {

/// Reads j[key] into value; a missing or mistyped field is one mepnav::Error naming `source` and
/// `field + key` (field: the path to j, e.g. "attempts[3].result.").
template <class T>
void read_field(const nlohmann::json& j, const char* key, T& value, const std::string& source, const std::string& field) {
  try {
    value = j.at(key).get<T>();
  } catch (const nlohmann::json::exception&) {
    throw Error({source, 0, 0, field + key}, "missing or not of the right type");
  }
}

}  // namespace mepnav::experiment::detail
