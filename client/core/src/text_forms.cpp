// URL, selection and band-range text forms (stream_client.hpp). The selection grammar itself is
// common's (selection.hpp, the server's query-parameter form); here it is also validate()d.

#include <cctype>
#include <charconv>
#include <cmath>
#include <string>
#include <vector>

#include "chihat/client/stream_client.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/base/text_parse.hpp"

namespace chihat::client {

namespace {

using text::parse_integer;
std::string quote(std::string_view t) { return text::quoted_excerpt(t); }

Error invalid(std::string message) { return make_error(ErrorCode::kInvalidArgument, std::move(message)); }

}  // namespace

std::string ServerUrl::text() const {
  const bool v6 = host.find(':') != std::string::npos;
  return "http://" + (v6 ? "[" + host + "]" : host) + ":" + std::to_string(port);
}

Result<ServerUrl> parse_server_url(std::string_view url) {
  const auto fail = [&](const std::string& why) { return invalid("URL " + quote(url) + ": " + why); };
  const std::size_t sep = url.find("://");
  if (sep == std::string_view::npos) return fail("expected ws://HOST:PORT or http://HOST:PORT");
  std::string scheme(url.substr(0, sep));
  for (char& c : scheme) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  if (scheme == "wss" || scheme == "https") return fail("TLS is not supported (use ws:// or http://)");
  if (scheme != "ws" && scheme != "http") return fail("scheme must be ws or http, not " + quote(scheme));
  std::string_view rest = url.substr(sep + 3);
  const std::size_t path_at = rest.find_first_of("/?#");
  std::string_view authority = rest.substr(0, path_at);
  const std::string_view path = path_at == std::string_view::npos ? std::string_view() : rest.substr(path_at);
  if (path.find_first_of("?#") != std::string_view::npos) return fail("queries and fragments are not allowed");
  if (!path.empty() && path != "/" && path != "/v1/stream" && path != "/v1/stream/") {
    return fail("path " + quote(path) + " is not the server's base (/ or /v1/stream)");
  }
  if (authority.find('@') != std::string_view::npos) return fail("user info is not supported");
  ServerUrl out;
  std::string_view port_text;
  if (!authority.empty() && authority.front() == '[') {
    const std::size_t close = authority.find(']');
    if (close == std::string_view::npos) return fail("unterminated [IPv6] host");
    out.host = std::string(authority.substr(1, close - 1));
    const std::string_view after = authority.substr(close + 1);
    if (!after.empty()) {
      if (after.front() != ':') return fail("expected :PORT after the [IPv6] host");
      port_text = after.substr(1);
      if (port_text.empty()) return fail("empty port");
    }
  } else {
    const std::size_t colon = authority.find(':');
    out.host = std::string(authority.substr(0, colon));
    if (colon != std::string_view::npos) {
      port_text = authority.substr(colon + 1);
      if (port_text.empty()) return fail("empty port");
      if (port_text.find(':') != std::string_view::npos) return fail("IPv6 hosts need brackets: ws://[::1]:PORT");
    }
  }
  if (out.host.empty()) return fail("empty host");
  for (char c : out.host) {
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '.' || c == '_' || c == ':' || c == '%')) {
      return fail("host " + quote(out.host) + " has a character that is not allowed in a host name");
    }
  }
  if (!port_text.empty()) {
    unsigned value = 0;
    if (!parse_integer(port_text, value) || value < 1 || value > 65535) {
      return fail("port " + quote(port_text) + " is not a number in 1..65535");
    }
    out.port = static_cast<std::uint16_t>(value);
  }
  return out;
}

Result<Selection> parse_selection_text(std::string_view text, std::size_t max_items) {
  auto selection = chihat::parse_selection_text(text, max_items);
  if (!selection) return selection;
  SelectionOptions options;
  options.max_indices = max_items;
  if (auto ok = validate(*selection, options); !ok) return ok.error();
  return selection;
}

Result<BandRange> parse_band_range(std::string_view text) {
  const auto fail = [&](const std::string& why) { return invalid("bands " + quote(text) + ": " + why); };
  const auto band = [&](std::string_view s, int& out) {
    return parse_integer(s, out) && out >= 0 && out <= kMaxSupportedBand;
  };
  BandRange range;
  const std::size_t colon = text.find(':');
  if (colon == std::string_view::npos) {
    if (!band(text, range.last)) return fail("expected A:B, A: or B with bands in 0.." + std::to_string(kMaxSupportedBand));
    return range;
  }
  if (!band(text.substr(0, colon), range.first)) {
    return fail("first band is not an integer in 0.." + std::to_string(kMaxSupportedBand));
  }
  const std::string_view last = text.substr(colon + 1);
  if (last.empty()) return range;  // to the model's max band
  if (!band(last, range.last)) return fail("last band is not an integer in 0.." + std::to_string(kMaxSupportedBand));
  if (range.first > range.last) return fail("first band above the last");
  return range;
}

}  // namespace chihat::client
