// The `v4l2` source's config section (one camera):
//   v4l2:
//     device: /dev/v4l/by-path/platform-...-video-index0   # required; /dev/videoN works too
//     input: 3                  # VIDIOC_S_INPUT first (e.g. an HDMI input); absent: keep
//     dv_timings_index: 48      # DV timings by VIDIOC_ENUM_DV_TIMINGS index, or
//     dv_timings:               # ... the first progressive timings of this size
//       width: 1280
//       height: 1024
//       fps: 60                 # optional; 0 / absent: any rate
//     pixel_format: GREY        # GREY, Y10, Y12, Y16 (kept as 16 bit), YUYV, UYVY (luma)
//     width: 1280               # optional, both or neither; absent: the device's size
//     height: 1024
//     buffer_count: 4           # mmap buffers asked of the driver, 2..32
//     poll_timeout_ms: 1000     # each expiry without a frame is counted
//     trigger_offset_us: 0      # with a GPIO trigger: pulse time - frame stamp
//     trigger_tolerance_us: 5000  # farthest pulse that still labels a frame
#include <memory>

#include "drivers/gpio/trigger_log.h"
#include "drivers/source_registry.h"
#include "drivers/v4l2/v4l2_source.h"

namespace alignd {

void registerV4l2Source(SourceRegistry& registry) {
  registry.add(
      "v4l2", [](YamlSection& s, const SourceContext& ctx) -> std::unique_ptr<FrameSource> {
        V4l2Options o;
        o.camera = ctx.camera;
        o.device = s.requiredString("device");
        o.input = static_cast<int>(s.integer("input", -1, -1, 255));
        o.dvTimingsIndex = static_cast<int>(s.integer("dv_timings_index", -1, -1, 4095));
        if (s.has("dv_timings")) {
          YamlSection dv = s.section("dv_timings");
          o.dvWidth = static_cast<int>(dv.integer("width", 0, 1, 16384));
          o.dvHeight = static_cast<int>(dv.integer("height", 0, 1, 16384));
          o.dvFps = dv.number("fps", 0.0, 0.0, 1000.0);
          if (!dv.has("width")) dv.error("width", "required");
          if (!dv.has("height")) dv.error("height", "required");
          dv.finish();
          if (o.dvTimingsIndex >= 0) {
            s.error("dv_timings", "give dv_timings or dv_timings_index, not both");
          }
        }
        const std::string format =
            s.choice("pixel_format", "GREY", {"GREY", "Y10", "Y12", "Y16", "YUYV", "UYVY"});
        if (!parsePixelLayout(format.c_str(), &o.pixelFormat)) o.pixelFormat = PixelLayout::kGrey;
        o.width = static_cast<int>(s.integer("width", 0, 0, 16384));
        o.height = static_cast<int>(s.integer("height", 0, 0, 16384));
        if ((o.width > 0) != (o.height > 0)) s.error("width", "give width and height together");
        o.bufferCount = static_cast<int>(s.integer("buffer_count", 4, 2, 32));
        o.pollTimeoutMs = static_cast<int>(s.integer("poll_timeout_ms", 1000, 1, 60'000));
        o.triggers = ctx.triggers;
        o.triggerOffsetNs = s.integer("trigger_offset_us", 0, -1'000'000, 1'000'000) * 1000;
        o.triggerToleranceNs = s.integer("trigger_tolerance_us", 5000, 0, 1'000'000) * 1000;
        s.finish();
        if (!s.ok()) return nullptr;
        return std::make_unique<V4l2Source>(o);
      });
}

}  // namespace alignd
