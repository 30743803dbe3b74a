#include "daemon/core/spsc_queue.h"

namespace alignd {

const char* toString(OverflowPolicy policy) {
  switch (policy) {
    case OverflowPolicy::kDropNewest:
      return "drop_newest";
    case OverflowPolicy::kBlock:
      return "block";
  }
  return "unknown";
}

}  // namespace alignd
