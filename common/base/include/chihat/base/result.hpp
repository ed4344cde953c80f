#pragma once
// Result<T>: a value or an Error. Bad input (files, messages, parameters) is reported through
// Result, never by throwing; exceptions are reserved for programmer errors and out-of-memory.
// Thread safety: plain value types. Ownership: Result owns its value or error.

#include <cassert>
#include <string>
#include <utility>
#include <variant>

namespace chihat {

// Error categories shared by the library, the tools and the server (mapped to exit codes and
// HTTP statuses at the boundary).
enum class ErrorCode {
  kInvalidArgument,  // a parameter out of range or malformed
  kIo,               // file could not be opened or read
  kParse,            // malformed file content (syntax, truncation, bad counts)
  kLimit,            // input exceeds a configured limit (counts, sizes)
  kInvalidMesh,      // parsed fine, but not a valid closed oriented solid
  kNotFound,
  kInternal,
};

const char* to_string(ErrorCode code) noexcept;

struct Error {
  ErrorCode code = ErrorCode::kInternal;
  std::string message;  // one line, names what and where: "file.off: line 12: ..."
};

template <class T>
class [[nodiscard]] Result {
 public:
  Result(T value) : state_(std::move(value)) {}          // NOLINT(google-explicit-constructor)
  Result(Error error) : state_(std::move(error)) {}      // NOLINT(google-explicit-constructor)

  bool ok() const noexcept { return state_.index() == 0; }
  explicit operator bool() const noexcept { return ok(); }

  T& value() & { assert(ok()); return std::get<0>(state_); }
  const T& value() const& { assert(ok()); return std::get<0>(state_); }
  T&& value() && { assert(ok()); return std::get<0>(std::move(state_)); }
  const Error& error() const { assert(!ok()); return std::get<1>(state_); }

  T* operator->() { return &value(); }
  const T* operator->() const { return &value(); }
  T& operator*() & { return value(); }
  const T& operator*() const& { return value(); }

 private:
  std::variant<T, Error> state_;
};

inline Error make_error(ErrorCode code, std::string message) { return Error{code, std::move(message)}; }

}  // namespace chihat
