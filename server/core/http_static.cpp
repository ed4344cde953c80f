// The web viewer's files (docs/web-viewer.md): GET / and GET /view/{id} answer the page,
// GET /web/{file} the scripts, styles and the .proto it loads, all read from the directory
// ServiceOptions::web_root. Plain file I/O bounded by kMaxStaticFileBytes; no sockets.
//
// Path rule: every segment after /web/ is 1..kMaxStaticNameBytes characters of
// A-Z a-z 0-9 . _ - that does not start with '.', at most kMaxStaticDepth of them. That refuses
// "..", hidden files and every percent escape (an encoded '/', '\' or NUL is never decoded into
// a path); the canonical path must still lie inside the canonical root, so a symbolic link out
// of the root is refused too.

#include <algorithm>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <optional>
#include <string>
#include <system_error>

#include "core/http_endpoints.hpp"
#include "core/http_response.hpp"

namespace chihat::server::api {

namespace {

namespace fs = std::filesystem;

std::string_view content_type_of(std::string_view name) {
  const auto dot = name.rfind('.');
  const std::string_view ext = dot == std::string_view::npos ? std::string_view{} : name.substr(dot + 1);
  if (ext == "html") return "text/html; charset=utf-8";
  if (ext == "js" || ext == "mjs") return "text/javascript; charset=utf-8";
  if (ext == "css") return "text/css; charset=utf-8";
  if (ext == "json" || ext == "map") return "application/json";
  if (ext == "proto" || ext == "txt" || ext == "md") return "text/plain; charset=utf-8";
  if (ext == "png") return "image/png";
  if (ext == "svg") return "image/svg+xml";
  if (ext == "ico") return "image/x-icon";
  if (ext == "wasm") return "application/wasm";
  return "application/octet-stream";
}

bool is_static_name(std::string_view segment) {
  if (segment.empty() || segment.size() > kMaxStaticNameBytes || segment.front() == '.') return false;
  for (const char c : segment) {
    const bool ok = (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '.' ||
                    c == '_' || c == '-';
    if (!ok) return false;
  }
  return true;
}

Response not_found(const Service& service, const Request& request, std::string message) {
  return error_response(service, request, http::status::not_found, error_code::kNotFound, message);
}

// The file `relative` (already checked by is_static_name) under the web root, with its ETag and
// caching headers, or the 304 / error that stands for it.
Response serve_file(const Service& service, const Request& request, const std::string& relative) {
  const std::string& root_text = service.options().web_root;
  if (root_text.empty()) return not_found(service, request, "the web viewer is not served (no --web-root)");
  std::error_code ec;
  const fs::path root = fs::canonical(root_text, ec);
  if (ec) return not_found(service, request, "the web viewer's directory " + root_text + " is missing");
  const fs::path path = fs::canonical(root / relative, ec);
  if (ec) return not_found(service, request, "no file '" + relative + "' in the web viewer");
  // canonical() resolved every link: what is served must still be below the root.
  const auto [root_end, path_it] = std::mismatch(root.begin(), root.end(), path.begin(), path.end());
  if (root_end != root.end() || !fs::is_regular_file(path, ec)) {
    return not_found(service, request, "no file '" + relative + "' in the web viewer");
  }
  const std::uintmax_t size = fs::file_size(path, ec);
  const auto modified = fs::last_write_time(path, ec);
  if (ec) return not_found(service, request, "no file '" + relative + "' in the web viewer");
  if (size > kMaxStaticFileBytes) {
    return error_response(service, request, http::status::internal_server_error, error_code::kInternal,
                          "web file '" + relative + "' is " + std::to_string(size) + " bytes, over the limit of " +
                              std::to_string(kMaxStaticFileBytes));
  }
  // Size and modification time stand for the content, so that a 304 reads nothing; a rebuilt
  // file gets a new time and so a new tag.
  const std::string etag = strong_etag("chihat-web " + path.string() + " " + std::to_string(size) + " " +
                                       std::to_string(modified.time_since_epoch().count()));
  if (etag_matches(header_field(request, http::field::if_none_match), etag)) {
    return not_modified(service, request,
                        {{http::field::etag, etag}, {http::field::cache_control, kRevalidateCacheControl}});
  }
  std::ifstream in(path, std::ios::binary);
  std::string body(static_cast<std::size_t>(size), '\0');
  if (!in.read(body.data(), static_cast<std::streamsize>(size))) {
    return error_response(service, request, http::status::internal_server_error, error_code::kInternal,
                          "cannot read web file '" + relative + "'");
  }
  Response r = make_response(service, request, http::status::ok, std::move(body), content_type_of(relative));
  r.set(http::field::etag, etag);
  r.set(http::field::cache_control, kRevalidateCacheControl);
  r.set("X-Content-Type-Options", "nosniff");
  return r;
}

}  // namespace

std::optional<Response> get_static(Service& service, const Request& request, const Target& target) {
  const auto& s = target.segments;
  const bool page = s.empty() || (s[0] == "view" && s.size() <= 2);
  const bool asset = !s.empty() && s[0] == "web";
  if (!page && !asset) return std::nullopt;
  const http::verb method = request.method();
  if (method != http::verb::get && method != http::verb::head) return method_not_allowed(service, request, "GET, HEAD");
  if (page) return serve_file(service, request, "index.html");
  if (s.size() < 2 || s.size() - 1 > kMaxStaticDepth) return not_found(service, request, "no such file");
  std::string relative;
  for (std::size_t i = 1; i < s.size(); ++i) {
    if (!is_static_name(s[i])) {
      return error_response(service, request, http::status::bad_request, error_code::kInvalidArgument,
                            "web file names are segments of A-Z a-z 0-9 . _ - not starting with '.'");
    }
    if (!relative.empty()) relative += '/';
    relative.append(s[i]);
  }
  return serve_file(service, request, relative);
}

bool is_same_origin(std::string_view origin, std::string_view host) {
  if (host.empty()) return false;
  for (const std::string_view scheme : {std::string_view("http://"), std::string_view("https://")}) {
    if (origin.size() == scheme.size() + host.size() && origin.substr(0, scheme.size()) == scheme &&
        origin.substr(scheme.size()) == host) {
      return true;
    }
  }
  return false;
}

}  // namespace chihat::server::api
