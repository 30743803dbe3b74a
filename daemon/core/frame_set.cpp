#include "daemon/core/frame_set.h"

namespace alignd {

const char* toString(DisparitySource source) {
  switch (source) {
    case DisparitySource::kFixed:
      return "fixed";
    case DisparitySource::kAltitude:
      return "altitude";
    case DisparitySource::kControl:
      return "control";
    case DisparitySource::kTracked:
      return "tracked";
  }
  return "unknown";
}

}  // namespace alignd
