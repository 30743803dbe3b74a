#pragma once

#include "daemon/core/set_item.h"
#include "daemon/core/status.h"

namespace alignd {

// What the write stage hands each set to: a session (SessionWriter), or a
// decorator in front of one (daemon/faults). write() stores the set's files
// and its index row from its record, or says why not.
//
// Thread safety: one thread (the writer stage) calls write().
// Ownership: write() borrows the set's frames for the duration of the call.
class SetWriter {
 public:
  virtual ~SetWriter() = default;
  virtual Status write(const SetItem& item) = 0;
};

}  // namespace alignd
