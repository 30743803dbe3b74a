#include "daemon/faults/fault_injection.h"

#include <thread>

namespace alignd {

Status DelayedSetWriter::write(const SetItem& item) {
  std::this_thread::sleep_for(delay_);
  return inner_->write(item);
}

std::unique_ptr<SetWriter> withFaults(const FaultInjection& faults,
                                      std::unique_ptr<SetWriter> writer) {
  if (faults.writeDelayMs > 0) {
    writer = std::make_unique<DelayedSetWriter>(std::move(writer),
                                                std::chrono::milliseconds(faults.writeDelayMs));
  }
  return writer;
}

}  // namespace alignd
