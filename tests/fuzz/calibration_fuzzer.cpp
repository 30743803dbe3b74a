// libFuzzer target: the calibration loader (OpenCV FileStorage YAML/XML text ->
// RigCalibration or an error naming the file and field). It must never throw
// or crash, and whatever it accepts passes validateCalibration.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>

#include "daemon/align/calibration.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  const alignd::Result<alignd::RigCalibration> r = alignd::parseCalibration(text, "fuzz.yml");
  if (r.isOk()) {
    if (!alignd::validateCalibration(r.value())) std::abort();
  } else if (r.message().find("fuzz.yml") == std::string::npos) {
    std::abort();  // every error names the file
  }
  return 0;
}
