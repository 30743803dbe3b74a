#pragma once

#include <chrono>
#include <memory>

#include "daemon/storage/set_writer.h"

namespace alignd {

// Faults the tests inject into a run, standing in for what the test machine
// does not have (a slow storage device). Never set in service: every field's
// default is "none", and none of them is a branch on the frame path; each is
// a decorator put in front of the part it slows or breaks.
struct FaultInjection {
  // `alignd replay --inject-write-delay-ms`: every set reaches storage this
  // long after the write stage took it, as on a slow device (the overload
  // tests). 0: none.
  int writeDelayMs = 0;

  bool any() const { return writeDelayMs > 0; }
};

// A SetWriter in front of another that sleeps `delay` before handing it each
// set; the set, and what the inner writer answers, pass through unchanged.
//
// Thread safety: as the inner writer (the writer stage's thread). Owns `inner`.
class DelayedSetWriter final : public SetWriter {
 public:
  DelayedSetWriter(std::unique_ptr<SetWriter> inner, std::chrono::milliseconds delay)
      : inner_(std::move(inner)), delay_(delay) {}
  Status write(const SetItem& item) override;

 private:
  std::unique_ptr<SetWriter> inner_;
  const std::chrono::milliseconds delay_;
};

// `writer` behind the decorators `faults` asks for; `writer` itself when none.
std::unique_ptr<SetWriter> withFaults(const FaultInjection& faults,
                                      std::unique_ptr<SetWriter> writer);

}  // namespace alignd
