#include "daemon/app/provenance.h"

#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/core/utility.hpp>
#include <sstream>
#include <system_error>

#include "daemon/app/version.h"

#ifdef ALIGND_HAVE_ARAVIS
#include <arv.h>
#endif
#ifdef ALIGND_HAVE_GPIOD
#include <gpiod.h>
#endif

namespace alignd {

namespace fs = std::filesystem;

BuildVersions buildVersions() {
  BuildVersions v;
  v.alignd = ALIGND_VERSION;
  v.gitRevision = ALIGND_GIT_REVISION;
  v.buildType = ALIGND_BUILD_TYPE;
  v.opencv = cv::getVersionString();
#ifdef ALIGND_HAVE_ARAVIS
  v.aravis = std::to_string(arv_get_major_version()) + "." +
             std::to_string(arv_get_minor_version()) + "." +
             std::to_string(arv_get_micro_version());
#else
  v.aravis = "not built in";
#endif
#ifdef ALIGND_HAVE_GPIOD
  v.libgpiod = gpiod_version_string();
#else
  v.libgpiod = "not built in";
#endif
  return v;
}

std::string versionText() {
  const BuildVersions v = buildVersions();
  std::string t =
      "alignd " + v.alignd + " (git " + v.gitRevision + ", " + v.buildType + " build)\n";
  t += "OpenCV " + v.opencv + "\n";
  t += "Aravis " + v.aravis + "\n";
  t += "libgpiod " + v.libgpiod + "\n";
  return t;
}

namespace {

Result<std::string> readFile(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  if (!in)
    return Status::error("'" + p.string() + "': cannot be read (" + std::strerror(errno) + ")");
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::string utcNow() {
  const std::time_t t = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof(buf), "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

// Copies `src` into <sessionDir>/calibration/ and describes it.
Result<nlohmann::json> copyCalibration(const fs::path& sessionDir, const std::string& src) {
  nlohmann::json j;
  j["file"] = fs::absolute(src).lexically_normal().string();
  const fs::path dir = sessionDir / "calibration";
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) return Status::error("'" + dir.string() + "': " + ec.message());
  const fs::path dst = dir / fs::path(src).filename();
  fs::copy_file(src, dst, fs::copy_options::overwrite_existing, ec);
  if (ec) {
    return Status::error("copy of calibration '" + src + "' to '" + dst.string() +
                         "': " + ec.message());
  }
  j["copy"] = fs::relative(dst, sessionDir).string();
  j["bytes"] = fs::file_size(dst, ec);
  return j;
}

}  // namespace

Status writeProvenance(const fs::path& sessionDir, const ProvenanceInput& input) {
  const BuildVersions v = buildVersions();
  nlohmann::json j;
  j["versions"] = {{"alignd", v.alignd},        {"git_revision", v.gitRevision},
                   {"build_type", v.buildType}, {"opencv", v.opencv},
                   {"aravis", v.aravis},        {"libgpiod", v.libgpiod}};
  j["created_utc"] = utcNow();
  char host[256] = {};
  if (gethostname(host, sizeof(host) - 1) == 0) j["host"] = host;
  j["command_line"] = input.commandLine;
  if (!input.configFile.empty()) {
    auto text = readFile(input.configFile);
    if (!text) return Status::error("provenance: config " + text.message());
    j["config"] = {{"file", fs::absolute(input.configFile).lexically_normal().string()},
                   {"text", text.value()}};
  } else {
    j["config"] = nullptr;
  }
  nlohmann::json cal = nlohmann::json::array();
  for (const std::string* f : {&input.calibration, &input.calibrationExtrinsics}) {
    if (f->empty()) continue;
    auto c = copyCalibration(sessionDir, *f);
    if (!c) return Status::error("provenance: " + c.message());
    cal.push_back(std::move(c).value());
  }
  j["calibration"] = std::move(cal);
  if (!input.alignment.is_null()) j["alignment"] = input.alignment;

  const fs::path dst = sessionDir / kProvenanceFile;
  const fs::path tmp = sessionDir / (std::string(kProvenanceFile) + ".tmp");
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    out << j.dump(2) << '\n';
    out.flush();
    if (!out) {
      std::error_code ignored;
      fs::remove(tmp, ignored);
      return Status::error("provenance: '" + tmp.string() + "' cannot be written");
    }
  }
  std::error_code ec;
  fs::rename(tmp, dst, ec);
  if (ec) {
    fs::remove(tmp, ec);
    return Status::error("provenance: '" + dst.string() + "': " + ec.message());
  }
  return Status::ok();
}

}  // namespace alignd
