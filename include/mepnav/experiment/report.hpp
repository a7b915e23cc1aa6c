// What an experiment produced and how it is reported: results.json (machine-readable, with the
// configuration) and report.md (the tables of docs/results.md, the course pictures).
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "mepnav/experiment/course.hpp"
#include "mepnav/experiment/on_policy.hpp"

namespace mepnav::experiment {

struct CourseAttempt {
  std::string attempt;  ///< "learned", "learned-retrained", "goal-only", "geometric", "oracle"
  std::string dir;      ///< relative to OUT
  std::uint64_t seed_index = 0;  ///< the entry of course_seeds (result.seed is the simulator seed made from it)
  CourseResult result;
};

struct ExperimentResult {
  std::vector<IterationRow> pretrain, grassland;
  std::vector<CourseAttempt> courses;
  double wall_s = 0;
  std::string final_weights;  ///< relative to OUT
  std::string config_yaml;    ///< the configuration used (to_yaml), after the quick settings
};

struct ExperimentOptions;
/// results.json: {"quick":..,"wall_s":..,"pretrain":[rows],"grassland":[rows],"courses":[...],"options":{..}}
std::string to_json(const ExperimentResult& result, const ExperimentOptions& options);
/// Its inverse for the result (experiment --resume): rows, course attempts (paths empty), wall_s,
/// final_weights, config_yaml. Throws mepnav::Error naming `source` and the field (e.g.
/// "grassland[2].samples") for text that is not such a file.
ExperimentResult experiment_result_from_json(const std::string& text, const std::string& source);


/// report.md for a finished experiment (written by run_experiment too). With `out` (the experiment's
/// directory), pictures that do not exist there are left out of the report.
std::string experiment_report(const ExperimentResult& result, const ExperimentOptions& options,
                              const std::filesystem::path& out = {});

}  // namespace mepnav::experiment
