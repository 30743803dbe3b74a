#include "daemon/core/yaml_reader.h"

#include <cmath>
#include <sstream>

namespace alignd {

YamlSection::YamlSection(YAML::Node node, std::string path,
                         std::shared_ptr<std::vector<std::string>> errors)
    : node_(std::move(node)), path_(std::move(path)), errors_(std::move(errors)) {}

YamlSection::YamlSection(YAML::Node node)
    : YamlSection(std::move(node), "", std::make_shared<std::vector<std::string>>()) {}

std::string YamlSection::where(const std::string& key) const {
  return path_.empty() ? key : path_ + "." + key;
}

void YamlSection::error(const std::string& key, const std::string& reason) {
  errors_->push_back("field '" + where(key) + "': " + reason);
}

bool YamlSection::has(const std::string& key) const {
  const YAML::Node& map = node_;
  return map.IsMap() && map[key] && !map[key].IsNull();
}

namespace {
// A default-constructed YAML::Node counts as defined (a null): absence is
// "undefined or null".
bool absent(const YAML::Node& n) {
  return !n || n.IsNull();
}
}  // namespace

YAML::Node YamlSection::get(const std::string& key) {
  known_.insert(key);
  if (!node_.IsMap()) return YAML::Node();
  // Const lookup: yaml-cpp's non-const operator[] inserts the key.
  const YAML::Node& map = node_;
  YAML::Node n = map[key];
  if (!n || n.IsNull()) return YAML::Node();
  return n;
}

std::optional<std::string> YamlSection::optionalString(const std::string& key) {
  YAML::Node n = get(key);
  if (absent(n)) return std::nullopt;
  if (!n.IsScalar()) {
    error(key, "expected a string");
    return std::nullopt;
  }
  return n.as<std::string>();
}

std::string YamlSection::string(const std::string& key, const std::string& fallback) {
  return optionalString(key).value_or(fallback);
}

std::string YamlSection::requiredString(const std::string& key) {
  if (!has(key)) {
    known_.insert(key);
    error(key, "missing (required)");
    return {};
  }
  auto s = optionalString(key);
  if (s && s->empty()) error(key, "must not be empty");
  return s.value_or("");
}

std::optional<double> YamlSection::optionalNumber(const std::string& key, double min, double max) {
  YAML::Node n = get(key);
  if (absent(n)) return std::nullopt;
  double v = 0.0;
  if (!n.IsScalar() || !YAML::convert<double>::decode(n, v) || !std::isfinite(v)) {
    error(key, "expected a number, got '" +
                   (n.IsScalar() ? n.Scalar()
                                 : std::string("a ") + (n.IsMap() ? "mapping" : "sequence")) +
                   "'");
    return std::nullopt;
  }
  if (v < min || v > max) {
    std::ostringstream os;
    os << "must be within [" << min << ", " << max << "], got " << v;
    error(key, os.str());
    return std::nullopt;
  }
  return v;
}

double YamlSection::number(const std::string& key, double fallback, double min, double max) {
  return optionalNumber(key, min, max).value_or(fallback);
}

std::int64_t YamlSection::integer(const std::string& key, std::int64_t fallback, std::int64_t min,
                                  std::int64_t max) {
  YAML::Node n = get(key);
  if (absent(n)) return fallback;
  std::int64_t v = 0;
  if (!n.IsScalar() || !YAML::convert<std::int64_t>::decode(n, v)) {
    error(key, "expected an integer, got '" +
                   (n.IsScalar() ? n.Scalar() : std::string("a non-scalar")) + "'");
    return fallback;
  }
  if (v < min || v > max) {
    error(key, "must be within [" + std::to_string(min) + ", " + std::to_string(max) + "], got " +
                   std::to_string(v));
    return fallback;
  }
  return v;
}

bool YamlSection::boolean(const std::string& key, bool fallback) {
  YAML::Node n = get(key);
  if (absent(n)) return fallback;
  bool v = false;
  if (!n.IsScalar() || !YAML::convert<bool>::decode(n, v)) {
    error(key, "expected true or false, got '" +
                   (n.IsScalar() ? n.Scalar() : std::string("a non-scalar")) + "'");
    return fallback;
  }
  return v;
}

std::string YamlSection::choice(const std::string& key, const std::string& fallback,
                                std::initializer_list<const char*> options) {
  auto v = optionalString(key);
  if (!v) return fallback;
  for (const char* o : options) {
    if (*v == o) return *v;
  }
  std::string list;
  for (const char* o : options) list += (list.empty() ? "" : ", ") + std::string(o);
  error(key, "expected one of " + list + ", got '" + *v + "'");
  return fallback;
}

YamlSection YamlSection::section(const std::string& key) {
  // Never assign to a YAML::Node that refers into the document: yaml-cpp's
  // operator= overwrites the referred node, not the handle.
  const YAML::Node n = get(key);
  if (!absent(n) && !n.IsMap()) {
    error(key, "expected a mapping (key: value lines)");
    return YamlSection(YAML::Node(YAML::NodeType::Map), where(key), errors_);
  }
  return YamlSection(absent(n) ? YAML::Node(YAML::NodeType::Map) : n, where(key), errors_);
}

std::vector<YamlSection> YamlSection::list(const std::string& key) {
  std::vector<YamlSection> out;
  YAML::Node n = get(key);
  if (absent(n)) return out;
  if (!n.IsSequence()) {
    error(key, "expected a list");
    return out;
  }
  const YAML::Node& seq = n;
  for (std::size_t i = 0; i < seq.size(); ++i) {
    const std::string p = where(key) + "[" + std::to_string(i) + "]";
    if (!seq[i].IsMap()) {
      errors_->push_back("field '" + p + "': expected a mapping");
      continue;
    }
    out.emplace_back(seq[i], p, errors_);
  }
  return out;
}

void YamlSection::finish() {
  if (!node_.IsMap()) return;
  for (const auto& kv : node_) {
    // A key that is itself a list or mapping (`? [a, b]: 1`) is no field name.
    if (!kv.first.IsScalar()) {
      errors_->push_back("section '" + (path_.empty() ? std::string("(top)") : path_) +
                         "': a key that is a list or mapping is not a field name");
      continue;
    }
    const std::string k = kv.first.Scalar();
    if (known_.count(k) == 0) error(k, "unknown key");
  }
}

}  // namespace alignd
