#pragma once

#include <string>

#include <nlohmann/json.hpp>

namespace alignd::ctl {

// The status document (schema in daemon/health/README.md) as a compact view
// for a person. Prints what is there: a missing member, or one of an
// unexpected type, is left out rather than an error, so that an older or
// newer daemon still gets a useful view.
// Thread safety: a pure function.
std::string formatStatus(const nlohmann::json& status);

// 1536 -> "1.5 KiB".
std::string formatBytes(double bytes);
// 3723.4 -> "1h 02m 03s".
std::string formatDuration(double seconds);

}  // namespace alignd::ctl
