// The GPIO trigger's config section:
//   trigger:
//     mode: master          # master: drive the cameras' trigger input;
//                           # slave: listen to a camera's strobe output
//     chip: gpiochip0       # name, /dev path, label or number; absent: find the line by name
//     line: 12              # offset on the chip, or the line's name ("CAM_TRIG")
//     rate_hz: 5            # master: pulses per second
//     pulse_width_us: 1000  # master: time the line is active per pulse (< the period)
//     edge: rising          # slave: rising or falling, the strobe's frame edge
//     active_low: false     # the line is active low
//     log_capacity: 1024    # edges kept for labelling frames (>= frames in flight)
#include "drivers/gpio/gpio_config.h"

#include <yaml-cpp/yaml.h>

#include <cmath>
#include <cstdint>
#include <string>

namespace alignd {

std::optional<GpioTriggerOptions> parseGpioTriggerSection(YamlSection& s) {
  GpioTriggerOptions o;
  o.mode = s.choice("mode", "master", {"master", "slave"}) == "slave"
               ? GpioTriggerOptions::Mode::kSlave
               : GpioTriggerOptions::Mode::kMaster;
  o.chip = s.string("chip", "");
  // `line` is a number (the offset) or a string (the name).
  if (!s.has("line")) {
    s.error("line", "required (an offset on the chip or a line name)");
  } else {
    const YAML::Node root = s.node();  // const: operator[] must not insert
    const YAML::Node line = root["line"];
    std::int64_t offset = -1;
    if (line.IsScalar() && YAML::convert<std::int64_t>::decode(line, offset)) {
      o.lineOffset = static_cast<int>(s.integer("line", 0, 0, 65535));
    } else {
      o.lineName = s.requiredString("line");
      if (o.lineName.empty()) s.error("line", "empty line name");
    }
  }
  const bool master = o.mode == GpioTriggerOptions::Mode::kMaster;
  o.rateHz = s.number("rate_hz", 5.0, 0.001, 10000.0);
  o.pulseWidthNs = s.integer("pulse_width_us", 1000, 1, 10'000'000) * 1000;
  if (master && static_cast<double>(o.pulseWidthNs) >= 1e9 / o.rateHz) {
    s.error("pulse_width_us", "must be shorter than the period 1/rate_hz (" +
                                  std::to_string(std::llround(1e6 / o.rateHz)) + " us)");
  }
  o.risingEdge = s.choice("edge", "rising", {"rising", "falling"}) == "rising";
  o.activeLow = s.boolean("active_low", false);
  o.logCapacity = static_cast<std::size_t>(s.integer("log_capacity", 1024, 2, 1 << 20));
  s.finish();
  if (!s.ok()) return std::nullopt;
  return o;
}

std::unique_ptr<GpioTrigger> makeGpioTrigger(YamlSection& s) {
  auto o = parseGpioTriggerSection(s);
  if (!o) return nullptr;
  return std::make_unique<GpioTrigger>(*o);
}

}  // namespace alignd
