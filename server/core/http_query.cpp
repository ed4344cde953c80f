#include "core/http_query.hpp"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cstdio>
#include <cstdlib>

#include <boost/url/parse.hpp>
#include <boost/url/pct_string_view.hpp>
#include <boost/url/rfc/pchars.hpp>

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

// Why Boost.URL refused `target` (its error says only "syntax error"), located: the first byte
// that a path or query may not hold unescaped, or the first '%' without two hex digits.
std::string describe_malformed_target(std::string_view target) {
  const auto hex = [](char c) { return std::isxdigit(static_cast<unsigned char>(c)) != 0; };
  for (std::size_t i = 0; i < target.size(); ++i) {
    const char c = target[i];
    if (c == '%') {
      if (i + 2 < target.size() && hex(target[i + 1]) && hex(target[i + 2])) continue;
      return "malformed percent-encoding at offset " + std::to_string(i) + " of the request target";
    }
    if (c == '/' || c == '?' || boost::urls::pchars(c)) continue;
    char code[8];
    std::snprintf(code, sizeof code, "0x%02x", static_cast<unsigned char>(c));
    return std::string("request target: byte ") + code + " at offset " + std::to_string(i) +
           " must be percent-encoded (RFC 3986)";
  }
  return "malformed request target";
}

}  // namespace

std::optional<Target> parse_target(std::string_view target, std::string& problem) {
  // Boost.URL's origin-form grammar (RFC 9112 §3.2.1, RFC 3986) splits the path from the query
  // and the query into parameters, and refuses what a URL may not hold unescaped; the API's own
  // rules (no empty inner segment, at most kMaxQueryParameters, no parameter twice) sit on top.
  if (target.empty() || target.front() != '/') {
    problem = "request target must be an absolute path";
    return std::nullopt;
  }
  const auto url = boost::urls::parse_origin_form(target);
  if (!url) {
    problem = describe_malformed_target(target);
    return std::nullopt;
  }
  Target out;
  // Segments stay encoded: a model id with an escape is not a model id (http_models.cpp).
  const auto segments = url->encoded_segments();
  std::size_t index = 0;
  for (const boost::urls::pct_string_view segment : segments) {
    ++index;
    if (!segment.empty()) {
      out.segments.emplace_back(segment.data(), segment.size());
    } else if (index < segments.size()) {  // a trailing slash ("/v1/models/") is tolerated
      problem = "empty path segment";
      return std::nullopt;
    }
  }
  if (!url->has_query()) return out;
  std::size_t count = 0;
  for (const boost::urls::param_pct_view param : url->encoded_params()) {
    if (param.key.empty() && !param.has_value) continue;  // "a&&b", a trailing '&'
    if (++count > kMaxQueryParameters) {
      problem = "too many query parameters";
      return std::nullopt;
    }
    // decode() leaves '+' alone (encoding_opts::space_as_plus is false), as the API documents.
    if (!out.query.emplace(param.key.decode(), param.value.decode()).second) {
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
    if (!text::parse_integer(parts[i], k[i]) || k[i] < -kMaxComponent || k[i] > kMaxComponent) {  // no std::abs(INT_MIN)
      return make_error(ErrorCode::kInvalidArgument, "k: '" + std::string(parts[i].substr(0, 32)) +
                                                         "' is not an integer within +-" +
                                                         std::to_string(kMaxComponent));
    }
  }
  return k;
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
