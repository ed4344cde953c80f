#include "config_file.hpp"

#include <nlohmann/json.hpp>

#include <iterator>
#include <sstream>
#include <string>

namespace chihat::server {

std::vector<CLI::ConfigItem> JsonOrKeyValueConfig::from_config(std::istream& input) const {
  std::string text((std::istreambuf_iterator<char>(input)), std::istreambuf_iterator<char>());
  const auto first = text.find_first_not_of(" \t\r\n");
  if (first == std::string::npos || text[first] != '{') {
    std::istringstream again(text);
    return CLI::ConfigBase::from_config(again);
  }
  const nlohmann::json doc = nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (doc.is_discarded() || !doc.is_object()) throw CLI::ParseError("config file: not a valid JSON object", 2);
  std::vector<CLI::ConfigItem> config_items;
  auto scalar = [](const nlohmann::json& v) {
    if (v.is_string()) return v.get<std::string>();
    if (v.is_boolean()) return std::string(v.get<bool>() ? "true" : "false");
    if (v.is_number() || v.is_null()) return v.dump();
    throw CLI::ParseError("config file: values must be strings, numbers, booleans or arrays of them", 2);
  };
  for (const auto& [key, value] : doc.items()) {
    CLI::ConfigItem item;
    item.name = key;
    if (value.is_array()) {
      for (const auto& v : value) item.inputs.push_back(scalar(v));
    } else {
      item.inputs.push_back(scalar(value));
    }
    config_items.push_back(std::move(item));
  }
  return config_items;
}

}  // namespace chihat::server
