// Every file in config/ parses: the daemon configs (*.yaml) through
// parseDaemonConfig, each camera's section through its source's factory in the
// registry, the `trigger:` section through makeGpioTrigger; the calibrations
// (*.yml) through loadCalibration. No device is opened: factories only build.
#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "daemon/align/calibration.h"
#include "daemon/app/daemon_config.h"
#include "drivers/source_registry.h"
#ifdef ALIGND_HAVE_GPIO
#include "drivers/gpio/gpio_config.h"
#include "tests/support/paths.h"
#endif

namespace alignd {
namespace {

namespace fs = std::filesystem;

const fs::path kConfigDir = fs::path(ALIGND_SOURCE_DIR) / "config";

std::vector<fs::path> filesEndingIn(const std::string& ext) {
  std::vector<fs::path> out;
  for (const auto& e : fs::directory_iterator(kConfigDir)) {
    if (e.is_regular_file() && e.path().extension() == ext) out.push_back(e.path());
  }
  std::sort(out.begin(), out.end());
  return out;
}

std::string readText(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

TEST(ShippedConfigs, TheDaemonConfigsThisTestKnowsAreThere) {
  const auto files = filesEndingIn(".yaml");
  for (const char* name :
       {"alignd.yaml", "fake-gige.yaml", "aravis-cameras.yaml", "v4l2-gpio.yaml"}) {
    EXPECT_NE(std::find(files.begin(), files.end(), kConfigDir / name), files.end()) << name;
  }
}

TEST(ShippedConfigs, EveryDaemonConfigParsesWithItsSourcesAndTrigger) {
  const auto files = filesEndingIn(".yaml");
  ASSERT_FALSE(files.empty());
  for (const fs::path& file : files) {
    SCOPED_TRACE(file.string());
    auto config = parseDaemonConfig(readText(file), file.string(), kConfigDir.string());
    ASSERT_TRUE(config) << config.message();
    ASSERT_GE(config->cameras.size(), 2u);
    auto errors = std::make_shared<std::vector<std::string>>();
    std::unique_ptr<RigTrigger> trigger;
    if (config->trigger.IsMap()) {
#ifdef ALIGND_HAVE_GPIO
      YamlSection section(config->trigger, "trigger", errors);
      trigger = makeGpioTrigger(section);
      EXPECT_NE(trigger, nullptr);
#else
      std::printf("%s: trigger section not checked (no libgpiod in this build)\n", file.c_str());
#endif
    }
    for (std::size_t i = 0; i < config->cameras.size(); ++i) {
      const CameraConfig& cam = config->cameras[i];
      if (!SourceRegistry::builtin().has(cam.source)) {
        std::printf("%s: %s: source '%s' not in this build, its section not checked\n",
                    file.c_str(), cam.path.c_str(), cam.source.c_str());
        continue;
      }
      YamlSection section(cam.section, cam.path + "." + cam.source, errors);
      SourceContext ctx;
      ctx.camera = static_cast<int>(i);
      ctx.configDir = config->configDir;
      if (trigger != nullptr) ctx.triggers = &trigger->log();
      auto source = SourceRegistry::builtin().create(cam.source, section, ctx);
      EXPECT_NE(source, nullptr) << cam.path;
    }
    for (const auto& e : *errors) ADD_FAILURE() << e;
  }
}

TEST(ShippedConfigs, TheFakeGigeConfigHasItsCalibrationForTheFakeCamerasRegion) {
  auto config = loadDaemonConfig((kConfigDir / "fake-gige.yaml").string());
  ASSERT_TRUE(config) << config.message();
  auto calibration = loadCalibration(config->calibration);
  ASSERT_TRUE(calibration) << calibration.message();
  EXPECT_EQ(calibration->cameraCount(), static_cast<int>(config->cameras.size()));
  for (const CameraConfig& cam : config->cameras) {
    ASSERT_EQ(cam.source, "aravis");
    EXPECT_EQ(cam.section["region"]["width"].as<int>(), calibration->imageSize.width);
    EXPECT_EQ(cam.section["region"]["height"].as<int>(), calibration->imageSize.height);
  }
}

TEST(ShippedConfigs, EveryCalibrationLoads) {
  const auto files = filesEndingIn(".yml");
  ASSERT_FALSE(files.empty());
  for (const fs::path& file : files) {
    auto calibration = loadCalibration(file.string());
    EXPECT_TRUE(calibration) << file << ": " << calibration.message();
  }
}

// The trigger section is checked, not only carried: a wrong field fails, and
// so does a trigger that is not a mapping.
TEST(ShippedConfigs, AWrongTriggerFieldIsAnError) {
  std::string text = readText(kConfigDir / "v4l2-gpio.yaml");
  auto config = parseDaemonConfig(text + "\n", "v4l2-gpio.yaml", kConfigDir.string());
  ASSERT_TRUE(config) << config.message();
  ASSERT_TRUE(config->trigger.IsMap());
  config->trigger["pulse_width_us"] = 300000;  // longer than 1/5 Hz
#ifdef ALIGND_HAVE_GPIO
  auto errors = std::make_shared<std::vector<std::string>>();
  YamlSection section(config->trigger, "trigger", errors);
  EXPECT_EQ(makeGpioTrigger(section), nullptr);
  ASSERT_EQ(errors->size(), 1u);
  EXPECT_NE(errors->front().find("trigger.pulse_width_us"), std::string::npos) << errors->front();
#endif
  std::string broken = text;
  broken.replace(broken.find("trigger:\n"), 9, "trigger: 5\nx_trigger:\n");
  EXPECT_FALSE(parseDaemonConfig(broken, "x.yaml", kConfigDir.string()));
}

}  // namespace
}  // namespace alignd
