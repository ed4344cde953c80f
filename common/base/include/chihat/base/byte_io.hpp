#pragma once
// Little-endian integers and IEEE-754 binary64 values in byte buffers, the same bytes on any host
// (Boost.Endian does the conversion; on little-endian hosts it is a plain copy). Every binary
// format of chihat (band files, cache entries, band payloads, content hashes) writes through
// these, so a layout is spelled once as a sequence of put_le / load_le calls.
//
// Ownership: the caller's buffers. Thread safety: pure functions. Complexity: O(sizeof(T)).

#include <bit>
#include <boost/endian/conversion.hpp>
#include <concepts>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string>
#include <type_traits>
#include <vector>

namespace chihat {

// A fixed-width unsigned or signed integer, or double (stored as its binary64 bit pattern).
template <class T>
concept LittleEndianValue = (std::integral<T> && !std::same_as<T, bool>) || std::same_as<T, double>;

// Writes `value` into the sizeof(T) bytes at `out`.
template <LittleEndianValue T>
void store_le(void* out, T value) noexcept {
  if constexpr (std::same_as<T, double>) {
    store_le(out, std::bit_cast<std::uint64_t>(value));
  } else {
    const T little = boost::endian::native_to_little(value);
    std::memcpy(out, &little, sizeof(T));
  }
}

// Reads a T from the sizeof(T) bytes at `in` (any alignment).
template <LittleEndianValue T>
T load_le(const void* in) noexcept {
  if constexpr (std::same_as<T, double>) {
    return std::bit_cast<double>(load_le<std::uint64_t>(in));
  } else {
    T little;
    std::memcpy(&little, in, sizeof(T));
    return boost::endian::little_to_native(little);
  }
}

// Appends the sizeof(T) bytes of `value` to `out` (std::string or std::vector of a byte type).
template <LittleEndianValue T, class Buffer>
void put_le(Buffer& out, T value) {
  const std::size_t at = out.size();
  out.resize(at + sizeof(T));
  store_le(out.data() + at, value);
}

}  // namespace chihat
