#include "drivers/source_registry.h"

namespace alignd {

#ifdef ALIGND_HAVE_ARAVIS
void registerAravisSource(SourceRegistry& registry);
#endif
#ifdef ALIGND_HAVE_V4L2
void registerV4l2Source(SourceRegistry& registry);
#endif

const SourceRegistry& SourceRegistry::builtin() {
  static const SourceRegistry registry = [] {
    SourceRegistry r;
    registerReplaySource(r);
#ifdef ALIGND_HAVE_ARAVIS
    registerAravisSource(r);
#endif
#ifdef ALIGND_HAVE_V4L2
    registerV4l2Source(r);
#endif
    return r;
  }();
  return registry;
}

void SourceRegistry::add(const std::string& name, SourceFactory factory) {
  factories_[name] = std::move(factory);
}

std::vector<std::string> SourceRegistry::names() const {
  std::vector<std::string> out;
  for (const auto& kv : factories_) out.push_back(kv.first);
  return out;
}

std::unique_ptr<FrameSource> SourceRegistry::create(const std::string& name, YamlSection& section,
                                                    const SourceContext& context) const {
  auto it = factories_.find(name);
  if (it == factories_.end()) return nullptr;
  return it->second(section, context);
}

}  // namespace alignd
