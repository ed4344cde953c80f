#pragma once
// The strict reading of what an HTTP request asks for (docs/server.md): its target (path
// segments and query parameters), query values, the response format from format= or Accept,
// and If-None-Match. Pure text functions, tested on their own; the routes use them through
// http_api.cpp.
// Thread safety: pure functions. Complexity: O(length of the text).

#include <initializer_list>
#include <map>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "chihat/base/result.hpp"
#include "chihat/exact/model_frame.hpp"
#include "core/band_formats.hpp"

namespace chihat::server {

// Query strings with more parameters than this are refused before parsing: no legitimate
// request needs more (a selection's runs are bounded separately).
inline constexpr std::size_t kMaxQueryParameters = 16;

// A parsed request target. Segments are views into the target (not percent-decoded: a model id
// with an escape is not a model id); query keys and values are percent-decoded copies.
struct Target {
  std::vector<std::string_view> segments;  // "/v1/models/x" -> {"v1", "models", "x"}
  std::map<std::string, std::string, std::less<>> query;
};

// nullopt with `problem` set (the message of the 400) when the target is malformed: not an
// absolute path, outside RFC 3986's origin form (a byte that must be escaped, a bad %XX escape:
// Boost.URL's grammar, the offset named), an empty inner segment, more than
// kMaxQueryParameters parameters, a parameter given twice. A trailing slash is tolerated.
std::optional<Target> parse_target(std::string_view target, std::string& problem);

// The decoded value of `name`, or null when absent; valid while `target` lives.
const std::string* query_value(const Target& target, std::string_view name);

// The first parameter (by name) not among `known`, so that a typo ("form=1") is an error
// rather than a silently ignored default.
std::optional<std::string> unknown_parameter(const Target& target, std::initializer_list<std::string_view> known);

// The response format: format= wins over Accept (media ranges by q, ties in the client's
// order); no preference means JSON. nullopt with `problem` set when nothing among `allowed`
// is acceptable.
std::optional<BandFormat> negotiate(const Target& target, std::string_view accept,
                                    std::initializer_list<BandFormat> allowed, std::string& problem);

// "l,m,n" with each |component| <= 1'000'000 (a bound far above any servable band).
Result<Wavenumber> parse_wavenumber(std::string_view text);

// If-None-Match against a strong ETag with the weak comparison (RFC 9110 13.1.2): W/"x"
// matches "x", "*" matches anything.
bool etag_matches(std::string_view if_none_match, std::string_view etag);

// The items of a comma-separated header value, surrounding spaces trimmed.
std::vector<std::string_view> header_list_items(std::string_view value);

}  // namespace chihat::server
