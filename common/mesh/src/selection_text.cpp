// The text form of a selection (selection.hpp), shared by the server's query parameters and the
// client's --selection option so that both sides accept exactly the same strings.

#include <charconv>
#include <cmath>
#include <string>
#include <vector>

#include "chihat/mesh/selection.hpp"
#include "chihat/base/text_parse.hpp"

namespace chihat {

namespace {

using text::parse_finite_double;
using text::parse_integer;
using text::split;
std::string quote(std::string_view t) { return text::quoted_excerpt(t); }

Error invalid(std::string message) { return make_error(ErrorCode::kInvalidArgument, std::move(message)); }

Result<std::vector<double>> numbers(std::string_view kind, std::string_view body, std::size_t count) {
  const auto parts = split(body, ',');
  if (parts.size() != count) {
    return invalid("selection " + std::string(kind) + ": expected " + std::to_string(count) + " numbers, got " +
                   std::to_string(parts.size()));
  }
  std::vector<double> values(count);
  for (std::size_t i = 0; i < count; ++i) {
    if (!parse_finite_double(parts[i], values[i])) {
      return invalid("selection " + std::string(kind) + ": " + quote(parts[i]) + " is not a finite number");
    }
  }
  return values;
}

}  // namespace

Result<Selection> parse_selection_text(std::string_view text, std::size_t max_items) {
  if (text.empty() || text == "all") return Selection::all();
  const std::size_t colon = text.find(':');
  if (colon == std::string_view::npos) {
    return invalid("selection " + quote(text) + ": expected all, indices:..., box:..., sphere:... or frustum:...");
  }
  const std::string_view kind = text.substr(0, colon);
  const std::string_view body = text.substr(colon + 1);
  if (kind == "indices") {
    const auto runs = split(body, ',');
    // "indices:" (no runs) is the canonical text of an empty index selection: it must parse back.
    if (runs.size() > max_items) {
      return make_error(ErrorCode::kLimit, "selection indices: " + std::to_string(runs.size()) +
                                               " runs, at most " + std::to_string(max_items) + " allowed");
    }
    std::vector<std::uint32_t> indices;
    std::vector<IndexRange> ranges;
    for (std::string_view run : runs) {
      const std::size_t dots = run.find("..");
      std::uint32_t a = 0, b = 0;
      if (dots == std::string_view::npos) {
        if (!parse_integer(run, a)) return invalid("selection indices: " + quote(run) + " is not a triangle index");
        indices.push_back(a);
      } else if (!parse_integer(run.substr(0, dots), a) || !parse_integer(run.substr(dots + 2), b) || a >= b) {
        return invalid("selection indices: " + quote(run) + " is not a run a..b with a < b");
      } else {
        ranges.push_back({a, b});
      }
    }
    return Selection::indices(std::move(indices), std::move(ranges));
  }
  if (kind == "box") {
    auto v = numbers(kind, body, 6);
    if (!v) return v.error();
    return Selection::box({(*v)[0], (*v)[1], (*v)[2]}, {(*v)[3], (*v)[4], (*v)[5]});
  }
  if (kind == "sphere") {
    auto v = numbers(kind, body, 4);
    if (!v) return v.error();
    return Selection::sphere({(*v)[0], (*v)[1], (*v)[2]}, (*v)[3]);
  }
  if (kind == "frustum") {
    std::string_view nums = body;
    bool front = false;
    if (const std::size_t at = body.rfind(",front="); at != std::string_view::npos) {
      const std::string_view flag = body.substr(at + 7);
      if (flag != "0" && flag != "1") return invalid("selection frustum: front must be 0 or 1, got " + quote(flag));
      front = flag == "1";
      nums = body.substr(0, at);
    }
    auto v = numbers(kind, nums, 13);
    if (!v) return v.error();
    FrustumSelection f;
    f.eye = {(*v)[0], (*v)[1], (*v)[2]};
    f.direction = {(*v)[3], (*v)[4], (*v)[5]};
    f.up = {(*v)[6], (*v)[7], (*v)[8]};
    f.fov_y_degrees = (*v)[9];
    f.aspect = (*v)[10];
    f.near = (*v)[11];
    f.far = (*v)[12];
    f.front_facing_only = front;
    return Selection::frustum(f);
  }
  return invalid("selection: unknown kind " + quote(kind) + " (all, indices, box, sphere, frustum)");
}


}  // namespace chihat
