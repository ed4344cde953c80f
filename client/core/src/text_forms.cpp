// URL (read by Boost.URL), selection and band-range text forms (stream_client.hpp). The
// selection grammar itself is common's (selection.hpp, the server's query-parameter form); here
// it is also validate()d.

#include <cctype>
#include <charconv>
#include <cmath>
#include <optional>
#include <string>
#include <vector>

#include <boost/url/authority_view.hpp>
#include <boost/url/parse.hpp>

#include "chihat/client/stream_client.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/base/text_parse.hpp"

namespace chihat::client {

namespace {

using text::parse_integer;
std::string quote(std::string_view t) { return text::quoted_excerpt(t); }

Error invalid(std::string message) { return make_error(ErrorCode::kInvalidArgument, std::move(message)); }

// Why the authority (everything after "scheme://") does not parse as RFC 3986 says: Boost.URL
// reports only that it does not, and these are the usual mistakes.
std::string authority_problem(std::string_view rest) {
  const std::string_view authority = rest.substr(0, rest.find_first_of("/?#"));
  if (boost::urls::parse_authority(authority)) {  // then what follows it is the problem
    const std::string_view after = rest.substr(authority.size());
    if (after.find_first_of("?#") != std::string_view::npos) return "queries and fragments are not allowed";
    return "path " + quote(after) + " is not the server's base (/ or /v1/stream)";
  }
  const std::string_view host_port = authority.substr(authority.find('@') + 1);
  std::string_view host = host_port;
  std::optional<std::string_view> port;
  if (!host_port.empty() && host_port.front() == '[') {
    const std::size_t close = host_port.find(']');
    if (close == std::string_view::npos) return "unterminated [IPv6] host";
    const std::string_view after = host_port.substr(close + 1);
    if (!after.empty() && after.front() != ':') return "expected :PORT after the [IPv6] host";
    host = host_port.substr(0, close + 1);
    if (!after.empty()) port = after.substr(1);
  } else {
    const std::size_t colon = host_port.find(':');
    if (colon != std::string_view::npos && host_port.find(':', colon + 1) != std::string_view::npos) {
      return "IPv6 hosts need brackets: ws://[::1]:PORT";
    }
    host = host_port.substr(0, colon);
    if (colon != std::string_view::npos) port = host_port.substr(colon + 1);
  }
  if (port && port->find_first_not_of("0123456789") != std::string_view::npos) {
    return "port " + quote(*port) + " is not a number in 1..65535";
  }
  if (!host.empty() && host.front() == '[') return quote(host) + " is not an IPv6 address";
  return "host " + quote(host) + " has a character that is not allowed in a host name";
}

}  // namespace

std::string ServerUrl::text() const {
  const bool v6 = host.find(':') != std::string::npos;
  return "http://" + (v6 ? "[" + host + "]" : host) + ":" + std::to_string(port);
}

Result<ServerUrl> parse_server_url(std::string_view url) {
  const auto fail = [&](const std::string& why) { return invalid("URL " + quote(url) + ": " + why); };
  // The scheme is checked first and by hand: Boost.URL would read "localhost:8080" as the
  // scheme "localhost" and give no hint that ws:// is missing.
  const std::size_t sep = url.find("://");
  if (sep == std::string_view::npos) return fail("expected ws://HOST:PORT or http://HOST:PORT");
  std::string scheme(url.substr(0, sep));
  for (char& c : scheme) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  if (scheme == "wss" || scheme == "https") return fail("TLS is not supported (use ws:// or http://)");
  if (scheme != "ws" && scheme != "http") return fail("scheme must be ws or http, not " + quote(scheme));
  const auto parsed = boost::urls::parse_uri(url);
  // Boost 1.81's parse_uri reads "ws://h:8x" as port 8 and path "x"; after an authority a path
  // starts with '/' (RFC 3986 path-abempty), so such a URL is a malformed authority.
  if (!parsed || (!parsed->encoded_path().empty() && parsed->encoded_path().front() != '/')) {
    return fail(authority_problem(url.substr(sep + 3)));
  }
  if (parsed->has_query() || parsed->has_fragment()) return fail("queries and fragments are not allowed");
  const std::string_view path = parsed->encoded_path();
  if (!path.empty() && path != "/" && path != "/v1/stream" && path != "/v1/stream/") {
    return fail("path " + quote(path) + " is not the server's base (/ or /v1/stream)");
  }
  if (parsed->has_userinfo()) return fail("user info is not supported");
  ServerUrl out;
  // Encoded, not decoded: an escape in a host name is refused below rather than resolved.
  out.host = std::string(parsed->encoded_host_address());
  if (parsed->has_port() && parsed->port().empty()) return fail("empty port");
  if (out.host.empty()) return fail("empty host");
  for (char c : out.host) {
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '.' || c == '_' || c == ':' || c == '%')) {
      return fail("host " + quote(out.host) + " has a character that is not allowed in a host name");
    }
  }
  if (parsed->has_port()) {
    unsigned value = 0;
    if (!parse_integer(parsed->port(), value) || value < 1 || value > 65535) {
      return fail("port " + quote(parsed->port()) + " is not a number in 1..65535");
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
