// Replacing a whole output directory as a unit (mepnav-label's dataset: labels.csv and summary.json
// must come from the same run). Files are atomic one by one (atomic_file.hpp); a directory is written
// as a hidden sibling, made durable, and swapped into place.
#pragma once

#include <filesystem>
#include <functional>

namespace mepnav::io {

/// Calls write(temp) on a fresh sibling directory "<parent>/.<name>.tmp.<pid>.<n>" (same parent, so
/// paths relative to the directory are the same in both), then:
///   1. files of the existing directory that write() did not produce are hard-linked (or copied) into
///      temp, so caches and the user's own files survive;
///   2. every file in temp, temp itself and afterwards the parent are fsync'ed;
///   3. temp is swapped with the existing directory by renameat2(RENAME_EXCHANGE), atomically: a
///      reader, or a kill at any instant, sees the old directory or the new one, never a mix (a new
///      directory is simply renamed into place);
///   4. the old contents, now at the temp path, are removed.
/// A kill can leave only a hidden ".<name>.tmp.<pid>.<n>" sibling; the next call for the same
/// directory removes those whose process is gone. On failure temp is removed, the existing directory
/// is untouched and mepnav::Error is thrown. Refuses (mepnav::Error) to replace a path that is not a
/// directory, or a directory holding subdirectories or special files (they cannot be carried over
/// atomically; a dataset directory holds only files).
void replace_directory_atomically(const std::filesystem::path& dir,
                                  const std::function<void(const std::filesystem::path&)>& write);

}  // namespace mepnav::io
