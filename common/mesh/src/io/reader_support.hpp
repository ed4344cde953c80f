#pragma once
// Private to common/mesh: what the mesh readers of io/ share. The input's name and limits with
// the one-line error builders, the number parsers, the guarded text scanners (TextCursor for
// token streams, LineReader + split_words for line-oriented formats), the vertex and triangle
// budgets and fan triangulation. Everything works on untrusted bytes: counts are checked before
// allocation, tokens are quoted escaped and shortened.
//
// The per-token and per-vertex helpers are inline here on purpose: the readers call them once
// per number or vertex, and without LTO a call into another translation unit costs measurably
// (an out-of-line non_finite_axis made a 269k-triangle binary PLY load 8 % slower).
// Thread safety: no shared state. Ownership: views into the caller's bytes.

#include <charconv>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <system_error>
#include <vector>

#include "chihat/base/result.hpp"
#include "chihat/base/text_parse.hpp"
#include "chihat/base/vec3.hpp"
#include "chihat/mesh/mesh.hpp"
#include "chihat/mesh/mesh_io.hpp"

namespace chihat::mesh_io_detail {

// ---------------------------------------------------------------------------------------------
// Messages

// Errors carry the input's name and a location; everything here builds one-line messages.
struct Context {
  std::string_view name;
  const MeshLimits& limits;

  Error error(ErrorCode code, const std::string& message) const;
  Error parse(const std::string& message) const { return error(ErrorCode::kParse, message); }
  Error limit(const std::string& message) const { return error(ErrorCode::kLimit, message); }
};

inline std::string str(std::uint64_t value) { return std::to_string(value); }
inline std::string str(std::int64_t value) { return std::to_string(value); }

// `token` in quotes, at most 32 bytes of it, control bytes, quotes and backslashes as \xNN.
std::string quote_token(std::string_view token);

// Index of the first non-finite coordinate, or -1. Inline: the readers check every vertex.
inline int non_finite_axis(const Vec3& v) {
  for (int axis = 0; axis < 3; ++axis) {
    if (!std::isfinite(v[axis])) return axis;
  }
  return -1;
}
// "coordinate y is nan" for the axis non_finite_axis found.
std::string non_finite_message(const Vec3& v, int axis);
// " (line N)".
std::string at_line(std::size_t line);
// "line N: ".
std::string line_prefix(std::size_t line);

// ---------------------------------------------------------------------------------------------
// Numbers

inline bool is_blank(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\v' || c == '\f'; }
inline bool is_space(char c) { return is_blank(c) || c == '\n'; }

// Out-of-line part of parse_double for tokens from_chars finds out of range.
bool parse_out_of_range_double(const char* first, const char* last, double& out);

// from_chars gives correctly rounded doubles (17-digit values round-trip exactly) independent of
// the locale. It rejects a leading '+', which some writers emit, so that is stripped first.
inline bool parse_double(std::string_view token, double& out) {
  const char* first = token.data();
  const char* last = first + token.size();
  if (first != last && *first == '+') ++first;
  if (first == last || *first == '+') return false;
  const auto [ptr, ec] = std::from_chars(first, last, out);
  if (ptr != last) return false;
  if (ec == std::errc::result_out_of_range) return parse_out_of_range_double(first, last, out);
  return ec == std::errc();
}

// An int64 filling the whole token, with an optional leading '+'.
inline bool parse_integer(std::string_view token, std::int64_t& out) {
  if (token.starts_with('+')) token.remove_prefix(1);
  return text::parse_integer(token, out);
}

// ASCII case-insensitive equality.
bool iequals(std::string_view a, std::string_view b);

// Whether `count` records of at least `record_bytes` each can fit in `available` bytes, without
// overflowing the product (counts come from untrusted headers).
inline bool fits(std::uint64_t count, std::uint64_t record_bytes, std::uint64_t available) {
  return record_bytes == 0 || count <= available / record_bytes;
}

// ---------------------------------------------------------------------------------------------
// Text scanners

// Whitespace-separated tokens of a text (OFF, ASCII PLY, ASCII STL), counting lines; '#' starts
// a comment to the end of the line when `hash_comments`. O(1) per byte.
class TextCursor {
 public:
  TextCursor(std::string_view text, std::size_t first_line, bool hash_comments)
      : text_(text), line_(first_line), hash_comments_(hash_comments) {}

  // Next whitespace-separated token; false at the end of the text. line() is then its line.
  bool next(std::string_view& token) {
    if (!skip_blank()) return false;
    const std::size_t start = pos_;
    while (pos_ < text_.size() && !ends_token(text_[pos_])) ++pos_;
    token = text_.substr(start, pos_ - start);
    return true;
  }

  // Token on the current line, without consuming it; empty when the line has no more tokens.
  std::string_view peek_on_line() const {
    std::size_t p = pos_;
    while (p < text_.size() && is_blank(text_[p])) ++p;
    if (p == text_.size() || text_[p] == '\n' || (hash_comments_ && text_[p] == '#')) return {};
    const std::size_t start = p;
    while (p < text_.size() && !ends_token(text_[p])) ++p;
    return text_.substr(start, p - start);
  }

  // Discards what is left of the current line (per-vertex colours, normals, face colours).
  void skip_line() {
    const std::size_t newline = text_.find('\n', pos_);
    if (newline == std::string_view::npos) {
      pos_ = text_.size();
    } else {
      pos_ = newline + 1;
      ++line_;
    }
  }

  std::size_t line() const { return line_; }
  std::size_t remaining() const { return text_.size() - pos_; }

 private:
  bool ends_token(char c) const { return is_space(c) || (hash_comments_ && c == '#'); }

  bool skip_blank() {
    while (pos_ < text_.size()) {
      const char c = text_[pos_];
      if (c == '\n') {
        ++line_;
        ++pos_;
      } else if (is_blank(c)) {
        ++pos_;
      } else if (c == '#' && hash_comments_) {
        const std::size_t newline = text_.find('\n', pos_);
        pos_ = newline == std::string_view::npos ? text_.size() : newline;
      } else {
        return true;
      }
    }
    return false;
  }

  std::string_view text_;
  std::size_t pos_ = 0;
  std::size_t line_;
  bool hash_comments_;
};

// The '\n'-separated lines of a text (PLY header, OBJ), numbered from 1; the last line may lack
// its newline. The line keeps a trailing '\r' (is_blank treats it as a blank).
class LineReader {
 public:
  explicit LineReader(std::string_view text) : text_(text) {}

  // Next line; false at the end of the text.
  bool next(std::string_view& line) {
    if (pos_ >= text_.size()) return false;
    const std::size_t newline = text_.find('\n', pos_);
    const std::size_t end = newline == std::string_view::npos ? text_.size() : newline;
    line = text_.substr(pos_, end - pos_);
    pos_ = newline == std::string_view::npos ? text_.size() : newline + 1;
    ++number_;
    return true;
  }

  std::size_t number() const { return number_; }  // of the line next() returned last
  std::size_t offset() const { return pos_; }      // where the following line starts

 private:
  std::string_view text_;
  std::size_t pos_ = 0;
  std::size_t number_ = 0;
};

// The blank-separated words of `line`, into `words` (cleared first, so a caller reuses its
// allocation across lines).
void split_words(std::string_view line, std::vector<std::string_view>& words);

// ---------------------------------------------------------------------------------------------
// Budgets and triangulation

// kLimit errors "<what> N vertices/triangles, more than the limit of M": vertex counts are also
// capped at 2^32 - 1 since triangles hold 32-bit indices.
std::optional<Error> check_vertex_budget(const Context& ctx, std::uint64_t count, const char* what);
std::optional<Error> check_triangle_budget(const Context& ctx, std::uint64_t count, const char* what);

// Fan triangulation of a polygon given one corner at a time: (v0, v1, v2), (v0, v2, v3), ...
class FanBuilder {
 public:
  explicit FanBuilder(std::vector<Triangle>& out) : out_(out) {}
  void begin() { corners_ = 0; }
  void add(std::uint32_t index) {
    if (corners_ == 0) {
      first_ = index;
    } else if (corners_ >= 2) {
      out_.push_back({first_, previous_, index});
    }
    previous_ = index;
    ++corners_;
  }

 private:
  std::vector<Triangle>& out_;
  std::uint32_t first_ = 0, previous_ = 0;
  std::uint64_t corners_ = 0;
};

}  // namespace chihat::mesh_io_detail
