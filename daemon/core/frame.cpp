#include "daemon/core/frame.h"

namespace alignd {

const char* toString(FrameStatus status) {
  switch (status) {
    case FrameStatus::kOk:
      return "ok";
    case FrameStatus::kIncomplete:
      return "incomplete";
    case FrameStatus::kTimeout:
      return "timeout";
    case FrameStatus::kDropped:
      return "dropped";
  }
  return "unknown";
}

}  // namespace alignd
