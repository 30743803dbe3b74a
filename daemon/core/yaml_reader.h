#pragma once

#include <cstdint>
#include <initializer_list>
#include <memory>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include <yaml-cpp/yaml.h>

namespace alignd {

// Checked reading of a YAML configuration section. Every getter validates type
// and range and records the key as known; finish() reports keys nobody asked
// for (typos). Errors are collected, each naming the full field path and the
// reason, e.g. "field 'storage.format': expected one of pgm, tiff, png, got 'jpg'".
//
// Thread safety: none needed (startup only). Sections share one error list.
class YamlSection {
 public:
  YamlSection(YAML::Node node, std::string path, std::shared_ptr<std::vector<std::string>> errors);
  // The root of a document.
  explicit YamlSection(YAML::Node node);

  bool has(const std::string& key) const;
  std::string string(const std::string& key, const std::string& fallback);
  std::optional<std::string> optionalString(const std::string& key);
  std::string requiredString(const std::string& key);
  double number(const std::string& key, double fallback, double min, double max);
  std::optional<double> optionalNumber(const std::string& key, double min, double max);
  std::int64_t integer(const std::string& key, std::int64_t fallback, std::int64_t min,
                       std::int64_t max);
  bool boolean(const std::string& key, bool fallback);
  std::string choice(const std::string& key, const std::string& fallback,
                     std::initializer_list<const char*> options);
  // A mapping child (an empty section when absent; an error when not a map).
  YamlSection section(const std::string& key);
  // A sequence of mappings.
  std::vector<YamlSection> list(const std::string& key);
  // The raw node (for sections handed to another parser, which must then
  // mark what it reads through a YamlSection of its own).
  YAML::Node node() const { return node_; }
  const std::string& path() const { return path_; }

  // Reports unknown keys of this section.
  void finish();
  void error(const std::string& key, const std::string& reason);
  const std::vector<std::string>& errors() const { return *errors_; }
  bool ok() const { return errors_->empty(); }

 private:
  std::string where(const std::string& key) const;
  YAML::Node get(const std::string& key);

  YAML::Node node_;
  std::string path_;
  std::shared_ptr<std::vector<std::string>> errors_;
  std::set<std::string> known_;
};

}  // namespace alignd
