#pragma once
// Small strict parsers for untrusted text (query parameters, command-line options, selection
// text): a whole string or nothing, no locale, no leading '+' or spaces. Pure functions,
// thread-safe, O(length).

#include <charconv>
#include <cmath>
#include <cstddef>
#include <string>
#include <string_view>
#include <system_error>
#include <vector>

namespace chihat::text {

// The parts between `sep`s (empty parts kept); an empty text has no parts.
inline std::vector<std::string_view> split(std::string_view text, char sep) {
  std::vector<std::string_view> parts;
  if (text.empty()) return parts;
  std::size_t start = 0;
  for (;;) {
    const std::size_t at = text.find(sep, start);
    parts.push_back(text.substr(start, at == std::string_view::npos ? std::string_view::npos : at - start));
    if (at == std::string_view::npos) break;
    start = at + 1;
  }
  return parts;
}

// An integer of type Int filling the whole text (in range); false otherwise, `out` then unspecified.
template <class Int>
bool parse_integer(std::string_view s, Int& out) {
  if (s.empty()) return false;
  const char* end = s.data() + s.size();
  auto [ptr, ec] = std::from_chars(s.data(), end, out);
  return ec == std::errc() && ptr == end;
}

// A finite double filling the whole text.
inline bool parse_finite_double(std::string_view s, double& out) {
  if (s.empty()) return false;
  const char* end = s.data() + s.size();
  auto [ptr, ec] = std::from_chars(s.data(), end, out);
  return ec == std::errc() && ptr == end && std::isfinite(out);
}

// 'text' in quotes, cut to `max` characters with "..." so that hostile or mistyped input cannot
// flood a one-line error message.
inline std::string quoted_excerpt(std::string_view text, std::size_t max = 80) {
  std::string out = "'";
  out += text.substr(0, max);
  if (text.size() > max) out += "...";
  out += "'";
  return out;
}

}  // namespace chihat::text
