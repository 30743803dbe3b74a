#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "daemon/core/status.h"
#include "daemon/core/yaml_reader.h"
#include "daemon/pipeline/frame_source.h"

namespace alignd {

class TriggerLog;

// What every source factory is told besides its own config section.
struct SourceContext {
  int camera = 0;
  std::string configDir;  // relative paths in the config are relative to this
  // Replay pacing from the command line; sources other than replay ignore it.
  bool fast = false;
  double rateFps = 0.0;
  std::int64_t epochRealtimeNs = 0;
  // The edges of the rig's GPIO trigger, when there is one (borrowed: it
  // outlives the sources); sources that can label frames with trigger ids use it.
  const TriggerLog* triggers = nullptr;
};

// Builds a source from its config section (e.g. the `replay:` mapping of one
// camera). Errors go into the section (they name the field); nullptr then.
using SourceFactory =
    std::function<std::unique_ptr<FrameSource>(YamlSection& section, const SourceContext& context)>;

// Sources by name ("replay", "aravis", "v4l2"), as the config's `source:`
// field selects them. The pipeline never knows which one it has.
//
// Thread safety: filled at startup, read-only afterwards.
class SourceRegistry {
 public:
  // The registry with every source this build has.
  static const SourceRegistry& builtin();

  void add(const std::string& name, SourceFactory factory);
  bool has(const std::string& name) const { return factories_.count(name) != 0; }
  std::vector<std::string> names() const;
  std::unique_ptr<FrameSource> create(const std::string& name, YamlSection& section,
                                      const SourceContext& context) const;

 private:
  std::map<std::string, SourceFactory> factories_;
};

// Registration functions of each driver (called by builtin()).
void registerReplaySource(SourceRegistry& registry);

}  // namespace alignd
