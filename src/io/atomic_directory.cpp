#include "mepnav/io/atomic_directory.hpp"

#include <fcntl.h>
#include <signal.h>
#include <stdio.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <string>
#include <system_error>

#include "mepnav/error.hpp"

namespace mepnav::io {

namespace fs = std::filesystem;

namespace {

std::atomic<unsigned> g_directory_counter{0};

void fsync_path(const fs::path& path, bool directory) {
  const int fd = ::open(path.c_str(), directory ? O_RDONLY | O_DIRECTORY : O_RDONLY);
  if (fd < 0) throw Error({path.string()}, std::string("cannot open to sync: ") + std::strerror(errno));
  const int rc = ::fsync(fd);
  const int saved = errno;
  ::close(fd);
  if (rc != 0) throw Error({path.string()}, std::string("fsync failed: ") + std::strerror(saved));
}

/// ".<name>.tmp." : the prefix of every temporary sibling of a directory called name.
std::string temp_prefix(const std::string& name) { return "." + name + ".tmp."; }

/// Removes siblings left by killed processes: ".<name>.tmp.<pid>.<n>" with no process <pid>.
void remove_stale_siblings(const fs::path& parent, const std::string& name) {
  std::error_code ec;
  const std::string prefix = temp_prefix(name);
  for (fs::directory_iterator it(parent, ec), end; !ec && it != end; it.increment(ec)) {
    const std::string entry = it->path().filename().string();
    if (entry.compare(0, prefix.size(), prefix) != 0) continue;
    const std::string rest = entry.substr(prefix.size());
    const std::size_t dot = rest.find('.');
    if (dot == std::string::npos || dot == 0) continue;
    char* end_ptr = nullptr;
    const long pid = std::strtol(rest.c_str(), &end_ptr, 10);
    if (end_ptr != rest.c_str() + dot || pid <= 0) continue;
    if (pid == ::getpid()) continue;
    if (::kill(static_cast<pid_t>(pid), 0) == 0 || errno != ESRCH) continue;  // alive (or not ours to judge)
    std::error_code rm;
    fs::remove_all(it->path(), rm);
  }
}

}  // namespace

void replace_directory_atomically(const fs::path& dir_in, const std::function<void(const fs::path&)>& write) {
  fs::path dir = dir_in.lexically_normal();
  if (!dir.has_filename()) dir = dir.parent_path();  // "ds/" -> "ds"
  const std::string name = dir.filename().string();
  if (name.empty() || name == "." || name == "..")
    throw Error({dir_in.string()}, "cannot replace this directory as a unit (give it by name, e.g. out/ds)");
  const fs::path parent = dir.has_parent_path() ? dir.parent_path() : fs::path(".");
  std::error_code ec;
  fs::create_directories(parent, ec);
  if (ec) throw Error({parent.string()}, "cannot create directory: " + ec.message());

  const bool exists = fs::exists(fs::symlink_status(dir, ec));
  if (exists) {
    if (!fs::is_directory(fs::symlink_status(dir, ec)))
      throw Error({dir.string()}, "exists and is not a directory (refusing to replace it)");
    for (const auto& entry : fs::directory_iterator(dir, ec)) {
      if (!entry.is_regular_file(ec) || entry.is_symlink(ec))
        throw Error({entry.path().string()},
                    "the output directory holds a subdirectory or special file, which cannot be replaced together "
                    "with it; use an empty or dataset directory");
    }
    if (ec) throw Error({dir.string()}, "cannot list: " + ec.message());
  }
  remove_stale_siblings(parent, name);

  const fs::path temp = parent / (temp_prefix(name) + std::to_string(::getpid()) + "." +
                                  std::to_string(g_directory_counter++));
  fs::remove_all(temp, ec);
  if (!fs::create_directory(temp, ec) || ec)
    throw Error({temp.string()}, "cannot create temporary directory: " + ec.message());
  try {
    write(temp);
    if (exists) {
      for (const auto& entry : fs::directory_iterator(dir)) {
        const fs::path target = temp / entry.path().filename();
        if (fs::exists(target, ec)) continue;
        fs::create_hard_link(entry.path(), target, ec);
        if (ec) fs::copy_file(entry.path(), target, ec);
        if (ec) throw Error({entry.path().string()}, "cannot carry over into the new directory: " + ec.message());
      }
    }
    for (const auto& entry : fs::directory_iterator(temp))
      if (entry.is_regular_file()) fsync_path(entry.path(), false);
    fsync_path(temp, true);
    if (exists) {
      if (::syscall(SYS_renameat2, AT_FDCWD, temp.c_str(), AT_FDCWD, dir.c_str(), 2 /* RENAME_EXCHANGE */) != 0) {
        if (errno != EINVAL && errno != ENOSYS && errno != ENOTSUP)
          throw Error({dir.string()}, std::string("cannot swap the new directory into place: ") + std::strerror(errno));
        // A file system without RENAME_EXCHANGE: two renames, with a moment in which dir is absent
        // (never a mix of old and new files).
        const fs::path old = parent / (temp_prefix(name) + std::to_string(::getpid()) + ".old." +
                                       std::to_string(g_directory_counter++));
        fs::rename(dir, old, ec);
        if (ec) throw Error({dir.string()}, "cannot move the old directory aside: " + ec.message());
        fs::rename(temp, dir, ec);
        if (ec) {
          std::error_code back;
          fs::rename(old, dir, back);
          throw Error({dir.string()}, "cannot rename the new directory into place: " + ec.message());
        }
        fs::rename(old, temp, ec);  // removed below with the rest
      }
    } else {
      fs::rename(temp, dir, ec);
      if (ec) throw Error({dir.string()}, "cannot rename the new directory into place: " + ec.message());
    }
    fsync_path(parent, true);
  } catch (...) {
    fs::remove_all(temp, ec);
    throw;
  }
  fs::remove_all(temp, ec);  // the old contents (or nothing)
}

}  // namespace mepnav::io
