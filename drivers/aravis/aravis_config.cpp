// The `aravis` source's config section (config/alignd.yaml documents it):
//   aravis:
//     address: 192.168.10.11    # IPv4, opened without discovery
//     device_id: Basler-21234567  # or the Aravis id, found by discovery
//     serial: "21234567"        # or the serial; with address/device_id: checked
//     pixel_format: Mono8       # Mono8 | Mono10 | Mono12 | Mono16
//     region: {x: 0, y: 0, width: 0, height: 0}   # 0 = the largest from x/y
//     exposure_us: 2000         # absent: the camera's setting
//     gain: 0                   # absent: the camera's setting (camera units, mostly dB)
//     frame_rate: 5             # free_run/hardware; absent: the camera's setting
//     trigger:
//       mode: software          # free_run | software | hardware
//       rate: 5                 # software: Hz at which the rig is fired together
//       source: Line1           # hardware: TriggerSource
//       activation: RisingEdge  # hardware: TriggerActivation
//     buffers: 8                # stream buffers, 2..64
//     packet_resend: true       # GigE Vision packet resend requests
//     clock_jump_ms: 500        # camera clock vs host: a larger step is a jump; 0 = off
//     reconnect: {initial_ms: 500, max_ms: 5000}
#include <arpa/inet.h>

#include <memory>
#include <mutex>
#include <sstream>

#include "drivers/aravis/aravis_source.h"
#include "drivers/source_registry.h"

namespace alignd {

namespace {

// The rig's software trigger: every software-triggered Aravis camera of one
// config shares it. Held by the sources (shared_ptr); a new one is made when
// the previous rig's sources are gone.
std::shared_ptr<SoftwareTriggerGroup> rigTrigger(double rateHz, YamlSection& trigger) {
  static std::mutex mutex;
  static std::weak_ptr<SoftwareTriggerGroup> current;
  std::lock_guard lock(mutex);
  std::shared_ptr<SoftwareTriggerGroup> group = current.lock();
  if (group != nullptr && group->rateHz() != rateHz) {
    std::ostringstream os;
    os << "must be the same for every software-triggered camera (the rig is fired together): "
       << rateHz << " here, " << group->rateHz() << " for an earlier camera";
    trigger.error("rate", os.str());
    return nullptr;
  }
  if (group == nullptr) {
    group = std::make_shared<SoftwareTriggerGroup>(rateHz);
    current = group;
  }
  group->expect();
  return group;
}

std::unique_ptr<FrameSource> createAravisSource(YamlSection& s, const SourceContext& ctx) {
  AravisOptions o;
  o.camera = ctx.camera;
  o.address = s.string("address", "");
  o.deviceId = s.string("device_id", "");
  o.serial = s.string("serial", "");
  if (o.address.empty() && o.deviceId.empty() && o.serial.empty()) {
    s.error("address", "one of address, device_id or serial is required");
  }
  if (!o.address.empty()) {
    in_addr parsed{};
    if (inet_pton(AF_INET, o.address.c_str(), &parsed) != 1) {
      s.error("address", "'" + o.address + "' is not an IPv4 address (use device_id for names)");
    }
    if (!o.deviceId.empty()) s.error("device_id", "give address or device_id, not both");
  }
  o.pixelFormat = s.choice("pixel_format", "Mono8", {"Mono8", "Mono10", "Mono12", "Mono16"});

  YamlSection region = s.section("region");
  o.x = static_cast<int>(region.integer("x", 0, 0, 65535));
  o.y = static_cast<int>(region.integer("y", 0, 0, 65535));
  o.width = static_cast<int>(region.integer("width", 0, 0, 65535));
  o.height = static_cast<int>(region.integer("height", 0, 0, 65535));
  region.finish();

  o.exposureUs = s.optionalNumber("exposure_us", 1.0, 1e8).value_or(0.0);
  o.gain = s.optionalNumber("gain", 0.0, 1000.0).value_or(-1.0);
  const std::optional<double> frameRate = s.optionalNumber("frame_rate", 0.001, 10000.0);
  o.frameRate = frameRate.value_or(0.0);

  YamlSection trigger = s.section("trigger");
  const std::string mode = trigger.choice("mode", "free_run", {"free_run", "software", "hardware"});
  auto parsedMode = parseAravisTriggerMode(mode);
  o.triggerMode = parsedMode ? parsedMode.value() : AravisTriggerMode::kFreeRun;
  const std::optional<double> rate = trigger.optionalNumber("rate", 0.001, 1000.0);
  const std::optional<std::string> source = trigger.optionalString("source");
  const std::optional<std::string> activation = trigger.optionalString("activation");
  if (o.triggerMode == AravisTriggerMode::kSoftware) {
    if (!rate) {
      trigger.error("rate", "missing (required with mode: software): frames per second");
    } else {
      o.triggerGroup = rigTrigger(*rate, trigger);
    }
    if (frameRate) s.error("frame_rate", "not with trigger mode software (trigger.rate sets it)");
  } else if (rate) {
    trigger.error("rate", "only with mode: software");
  }
  if (o.triggerMode == AravisTriggerMode::kHardware) {
    o.triggerSource = source.value_or("Line1");
    o.triggerActivation = activation.value_or("RisingEdge");
  } else {
    if (source) trigger.error("source", "only with mode: hardware");
    if (activation) trigger.error("activation", "only with mode: hardware");
  }
  trigger.finish();

  o.nBuffers = static_cast<int>(s.integer("buffers", 8, 2, 64));
  o.packetResend = s.boolean("packet_resend", true);
  o.clockJumpThreshold = std::chrono::milliseconds(s.integer("clock_jump_ms", 500, 0, 3'600'000));

  YamlSection reconnect = s.section("reconnect");
  o.reconnectInitial = std::chrono::milliseconds(reconnect.integer("initial_ms", 500, 10, 600'000));
  o.reconnectMax = std::chrono::milliseconds(reconnect.integer("max_ms", 5000, 10, 600'000));
  if (o.reconnectMax < o.reconnectInitial) {
    reconnect.error("max_ms", "must be >= initial_ms");
  }
  reconnect.finish();

  s.finish();
  if (!s.ok()) return nullptr;
  return std::make_unique<AravisSource>(std::move(o));
}

}  // namespace

void registerAravisSource(SourceRegistry& registry) {
  registry.add("aravis", &createAravisSource);
}

}  // namespace alignd
