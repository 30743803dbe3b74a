// libFuzzer target: the daemon config parser (YAML text -> DaemonConfig or an
// error naming the file and field). It must never throw, crash or accept a
// config whose values are out of their documented ranges.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>

#include "daemon/app/daemon_config.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  const alignd::Result<alignd::DaemonConfig> r =
      alignd::parseDaemonConfig(text, "fuzz.yaml", "/etc/alignd");
  if (r.isOk()) {
    const alignd::DaemonConfig& c = r.value();
    // An accepted config satisfies what the parser promises.
    if (c.cameras.size() < 2) std::abort();
    if (c.calibration.empty()) std::abort();
  } else if (r.message().find("fuzz.yaml") == std::string::npos) {
    std::abort();  // every error names the file
  }
  return 0;
}
