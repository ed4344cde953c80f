#include "core/http_query.hpp"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cstdlib>

#include <boost/url/pct_string_view.hpp>

#include "chihat/base/text_parse.hpp"

namespace chihat::server {

namespace {

std::string_view trim_spaces(std::string_view text) {
  while (!text.empty() && text.front() == ' ') text.remove_prefix(1);
  while (!text.empty() && text.back() == ' ') text.remove_suffix(1);
  return text;
}

// One media range of an Accept header: its lower-cased type and quality (1 unless a valid q=).
struct MediaRange {
  std::string type;
  double q = 1;
  std::size_t order = 0;
};

MediaRange parse_media_range(std::string_view item, std::size_t order) {
  MediaRange range;
  range.order = order;
  const std::size_t semi = item.find(';');
  if (semi != std::string_view::npos) {
    for (std::string_view p : text::split(item.substr(semi + 1), ';')) {
      while (!p.empty() && p.front() == ' ') p.remove_prefix(1);
      if (p.substr(0, 2) != "q=") continue;
      double v = 1;
      auto [ptr, ec] = std::from_chars(p.data() + 2, p.data() + p.size(), v);
      if (ec == std::errc() && ptr == p.data() + p.size() && v >= 0 && v <= 1) range.q = v;
    }
  }
  range.type = std::string(trim_spaces(item.substr(0, semi)));
  std::transform(range.type.begin(), range.type.end(), range.type.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return range;
}

}  // namespace

std::optional<Target> parse_target(std::string_view target, std::string& problem) {
  // Boost.URL's parse_origin_form is not used for the split: its RFC 3986 grammar refuses bytes
  // that Beast admits into a target ('|', '{', '"', non-ASCII, a '%' in the path) and that the
  // API answers specifically today (406 for format=a|b, 400 "model ids are ..." for an id with
  // an escape). Boost.URL decodes the escapes (percent_decode).
  Target out;
  const std::size_t q = target.find('?');
  const std::string_view path = target.substr(0, q);
  if (path.empty() || path.front() != '/') {
    problem = "request target must be an absolute path";
    return std::nullopt;
  }
  const auto segments = text::split(path.substr(1), '/');
  for (std::size_t i = 0; i < segments.size(); ++i) {
    if (!segments[i].empty()) {
      out.segments.push_back(segments[i]);
    } else if (i + 1 < segments.size()) {  // a trailing slash ("/v1/models/") is tolerated
      problem = "empty path segment";
      return std::nullopt;
    }
  }
  if (q == std::string_view::npos) return out;
  std::size_t count = 0;
  for (const std::string_view pair : text::split(target.substr(q + 1), '&')) {
    if (pair.empty()) continue;
    if (++count > kMaxQueryParameters) {
      problem = "too many query parameters";
      return std::nullopt;
    }
    const std::size_t eq = pair.find('=');
    bool ok_key = true, ok_value = true;
    std::string key = percent_decode(pair.substr(0, eq), ok_key);
    std::string value = eq == std::string_view::npos ? std::string() : percent_decode(pair.substr(eq + 1), ok_value);
    if (!ok_key || !ok_value) {
      problem = "malformed percent-encoding in the query";
      return std::nullopt;
    }
    if (!out.query.emplace(std::move(key), std::move(value)).second) {
      problem = "query parameter given twice";
      return std::nullopt;
    }
  }
  return out;
}

const std::string* query_value(const Target& target, std::string_view name) {
  auto it = target.query.find(name);
  return it == target.query.end() ? nullptr : &it->second;
}

std::optional<std::string> unknown_parameter(const Target& target, std::initializer_list<std::string_view> known) {
  for (const auto& [key, value] : target.query) {
    if (std::find(known.begin(), known.end(), key) == known.end()) return key;
  }
  return std::nullopt;
}

std::optional<BandFormat> negotiate(const Target& target, std::string_view accept,
                                    std::initializer_list<BandFormat> allowed, std::string& problem) {
  auto permitted = [&](BandFormat f) { return std::find(allowed.begin(), allowed.end(), f) != allowed.end(); };
  if (const std::string* format = query_value(target, "format")) {
    for (BandFormat f : {BandFormat::kJson, BandFormat::kProtobuf, BandFormat::kNpy}) {
      if (*format == to_string(f) && permitted(f)) return f;
    }
    problem = "format '" + format->substr(0, 32) + "' not offered here";
    return std::nullopt;
  }
  if (accept.empty()) return BandFormat::kJson;
  // At most 32 ranges are read: a longer Accept is hostile or broken, and its head decides.
  constexpr std::size_t kMaxMediaRanges = 32;
  std::vector<MediaRange> ranges;
  for (const std::string_view item : text::split(accept, ',')) {
    if (ranges.size() == kMaxMediaRanges) break;
    ranges.push_back(parse_media_range(item, ranges.size()));
  }
  std::stable_sort(ranges.begin(), ranges.end(), [](const MediaRange& a, const MediaRange& b) { return a.q > b.q; });
  for (const MediaRange& r : ranges) {
    if (r.q <= 0) continue;  // q=0 excludes
    if (r.type == "*/*" || r.type == "application/*") {
      for (BandFormat f : allowed) return f;
    }
    if (r.type == "application/json" && permitted(BandFormat::kJson)) return BandFormat::kJson;
    if ((r.type == "application/protobuf" || r.type == "application/x-protobuf") && permitted(BandFormat::kProtobuf)) {
      return BandFormat::kProtobuf;
    }
    if ((r.type == "application/x-npy" || r.type == "application/octet-stream") && permitted(BandFormat::kNpy)) {
      return BandFormat::kNpy;
    }
  }
  problem = "none of the Accept types is offered; use application/json";
  if (permitted(BandFormat::kProtobuf)) problem += ", application/protobuf";
  if (permitted(BandFormat::kNpy)) problem += ", application/x-npy";
  return std::nullopt;
}

Result<Wavenumber> parse_wavenumber(std::string_view text) {
  constexpr int kMaxComponent = 1'000'000;
  const auto parts = text::split(text, ',');
  if (parts.size() != 3) return make_error(ErrorCode::kInvalidArgument, "k: expected three integers l,m,n");
  Wavenumber k{};
  for (std::size_t i = 0; i < 3; ++i) {
    if (!text::parse_integer(parts[i], k[i]) || std::abs(k[i]) > kMaxComponent) {
      return make_error(ErrorCode::kInvalidArgument, "k: '" + std::string(parts[i].substr(0, 32)) +
                                                         "' is not an integer within +-" +
                                                         std::to_string(kMaxComponent));
    }
  }
  return k;
}

std::string percent_decode(std::string_view text, bool& ok) {
  // make_pct_string_view checks the escapes only (any other byte passes, as Beast let it into
  // the target); decode() leaves '+' alone by default, unlike Boost.URL's params views.
  const auto escaped = boost::urls::make_pct_string_view(text);
  ok = escaped.has_value();
  return ok ? escaped->decode() : std::string();
}

bool etag_matches(std::string_view if_none_match, std::string_view etag) {
  for (std::string_view item : header_list_items(if_none_match)) {
    if (item == "*") return true;
    if (item.substr(0, 2) == "W/") item.remove_prefix(2);
    if (item == etag) return true;
  }
  return false;
}

std::vector<std::string_view> header_list_items(std::string_view value) {
  std::vector<std::string_view> items = text::split(value, ',');
  for (std::string_view& item : items) item = trim_spaces(item);
  return items;
}

}  // namespace chihat::server
