#pragma once

#include <string>

#include "daemon/core/status.h"
#include "daemon/pipeline/frame_source.h"
#include "drivers/gpio/trigger_log.h"

namespace alignd {

// A trigger line that runs beside the cameras of a rig (the config's top-level
// `trigger:` section; GpioTrigger is the one this build has). The daemon opens
// and starts it before the sources, hands its log() to them (SourceContext::
// triggers) so that frames carry its trigger ids, stops it after them, and
// reports counters() and lost() in health.
//
// Header only, without libgpiod, so that the daemon can hold one in builds
// without it.
//
// Thread safety: open/start/stop from the control thread; log(), counters(),
// lost() from any thread; lostReason() once lost() returned true.
class RigTrigger {
 public:
  virtual ~RigTrigger() = default;
  virtual Status open() = 0;
  virtual Status start() = 0;
  virtual void stop() = 0;
  virtual const TriggerLog& log() const = 0;
  virtual std::string name() const = 0;
  virtual SourceCounters counters() const = 0;
  virtual bool lost() const = 0;
  virtual std::string lostReason() const = 0;
};

}  // namespace alignd
