// The `replay` source's config section:
//   replay:
//     path: flight/cam0          # video file or image directory (required)
//     timestamps: flight/cam0/timestamps.csv   # optional
//     rate: 0                    # FPS; 0 = the recorded rate
//     fast: false                # as fast as the pipeline takes frames
#include <filesystem>

#include "drivers/replay/replay_source.h"
#include "drivers/source_registry.h"

namespace alignd {

namespace {

std::string resolve(const std::string& path, const std::string& base) {
  if (path.empty() || base.empty() || std::filesystem::path(path).is_absolute()) return path;
  return (std::filesystem::path(base) / path).lexically_normal().string();
}

}  // namespace

void registerReplaySource(SourceRegistry& registry) {
  registry.add("replay",
               [](YamlSection& s, const SourceContext& ctx) -> std::unique_ptr<FrameSource> {
                 ReplayOptions o;
                 o.camera = ctx.camera;
                 o.path = resolve(s.requiredString("path"), ctx.configDir);
                 o.timestampsPath = resolve(s.string("timestamps", ""), ctx.configDir);
                 o.rateFps = s.number("rate", ctx.rateFps, 0.0, 10000.0);
                 o.fast = s.boolean("fast", ctx.fast);
                 o.epochRealtimeNs = ctx.epochRealtimeNs;
                 s.finish();
                 if (!s.ok()) return nullptr;
                 return std::make_unique<ReplaySource>(o);
               });
}

}  // namespace alignd
