#include "reader_support.hpp"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <utility>

namespace chihat::mesh_io_detail {

Error Context::error(ErrorCode code, const std::string& message) const {
  std::string text;
  text.reserve(name.size() + 2 + message.size());
  text.append(name).append(": ").append(message);
  return make_error(code, std::move(text));
}

// Tokens come from untrusted bytes: quote them shortened and with control bytes escaped, so a
// binary blob cannot break the one-line message format.
std::string quote_token(std::string_view token) {
  constexpr std::size_t kMaxShown = 32;
  std::string out = "'";
  for (std::size_t i = 0; i < token.size() && i < kMaxShown; ++i) {
    const auto c = static_cast<unsigned char>(token[i]);
    if (c >= 0x20 && c < 0x7f && c != '\'' && c != '\\') {
      out.push_back(static_cast<char>(c));
    } else {
      constexpr char kHex[] = "0123456789abcdef";
      out.append("\\x").push_back(kHex[c >> 4]);
      out.push_back(kHex[c & 15]);
    }
  }
  if (token.size() > kMaxShown) out.append("...");
  out.push_back('\'');
  return out;
}

std::string non_finite_message(const Vec3& v, int axis) {
  const double value = v[axis];
  const char* described = std::isnan(value) ? "nan" : value > 0 ? "inf" : "-inf";
  return std::string("coordinate ") + "xyz"[axis] + " is " + described;
}

std::string at_line(std::size_t line) { return " (line " + str(std::uint64_t{line}) + ")"; }
std::string line_prefix(std::size_t line) { return "line " + str(std::uint64_t{line}) + ": "; }

bool parse_out_of_range_double(const char* first, const char* last, double& out) {
  // from_chars leaves `out` alone on overflow (and on some underflows). strtod gives inf or the
  // correctly rounded subnormal; overflow then fails the finiteness check with a clear message.
  // It is locale dependent, so its result only counts when it consumed the whole token.
  const std::string copy(first, last);
  char* end = nullptr;
  errno = 0;
  const double value = std::strtod(copy.c_str(), &end);
  if (end != copy.c_str() + copy.size()) return false;
  out = value;
  return true;
}

bool iequals(std::string_view a, std::string_view b) {
  if (a.size() != b.size()) return false;
  const auto lower = [](char c) { return c >= 'A' && c <= 'Z' ? static_cast<char>(c + 32) : c; };
  for (std::size_t i = 0; i < a.size(); ++i) {
    if (lower(a[i]) != lower(b[i])) return false;
  }
  return true;
}

void split_words(std::string_view line, std::vector<std::string_view>& words) {
  words.clear();
  for (std::size_t i = 0; i < line.size();) {
    while (i < line.size() && is_blank(line[i])) ++i;
    const std::size_t start = i;
    while (i < line.size() && !is_blank(line[i])) ++i;
    if (i > start) words.push_back(line.substr(start, i - start));
  }
}

std::optional<Error> check_vertex_budget(const Context& ctx, std::uint64_t count, const char* what) {
  const std::uint64_t cap =
      std::min<std::uint64_t>(ctx.limits.max_vertices, std::numeric_limits<std::uint32_t>::max());
  if (count > cap) {
    return ctx.limit(std::string(what) + " " + str(count) + " vertices, more than the limit of " +
                     str(cap));
  }
  return std::nullopt;
}

std::optional<Error> check_triangle_budget(const Context& ctx, std::uint64_t count, const char* what) {
  if (count > ctx.limits.max_triangles) {
    return ctx.limit(std::string(what) + " " + str(count) + " triangles, more than the limit of " +
                     str(std::uint64_t{ctx.limits.max_triangles}));
  }
  return std::nullopt;
}

}  // namespace chihat::mesh_io_detail
