// Whole-file reads and crash-safe writes, and the host name processes report themselves by.
#pragma once

#include <string>
#include <string_view>

#include "common/status.h"

namespace locus {

// Reads the whole file. NotFound if it cannot be opened.
StatusOr<std::string> ReadFile(const std::string& path);

// Writes `contents` to `path` atomically: a temporary file in the same directory, fsync, rename
// over `path`, fsync of the directory. A crash leaves either the old file or the new one.
Status WriteFileAtomic(const std::string& path, std::string_view contents);

// This machine's host name (gethostname), "" if it cannot be read.
std::string HostName();

}  // namespace locus
