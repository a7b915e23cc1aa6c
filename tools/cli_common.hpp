// Shared by the thin mains in tools/: run a CLI body, print any mepnav::Error as one line, exit 1.
#pragma once

#include <CLI/CLI.hpp>

#include <exception>
#include <iostream>
#include <string>

#include "mepnav/error.hpp"

namespace mepnav::cli {

/// Parses argv with app, then calls body(). Returns the process exit code: 0 on success, 1 with one
/// line "NAME: error: ..." on stderr for bad input (mepnav::Error) or any other failure, 2 for bad
/// command-line flags (CLI11's own message).
template <class Body>
int run(CLI::App& app, int argc, char** argv, Body&& body) {
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  try {
    body();
    return 0;
  } catch (const mepnav::Error& e) {
    std::cerr << app.get_name() << ": error: " << e.what() << "\n";
  } catch (const std::exception& e) {
    std::cerr << app.get_name() << ": error: " << e.what() << "\n";
  }
  return 1;
}

}  // namespace mepnav::cli
