#pragma once

#include <memory>
#include <optional>

#include "daemon/core/yaml_reader.h"
#include "drivers/gpio/gpio_trigger.h"

namespace alignd {

// The GPIO trigger's config section (documented in gpio_config.cpp). Errors go
// into the section, each naming its field; std::nullopt / nullptr then.
std::optional<GpioTriggerOptions> parseGpioTriggerSection(YamlSection& section);
std::unique_ptr<GpioTrigger> makeGpioTrigger(YamlSection& section);

}  // namespace alignd
