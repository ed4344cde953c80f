#include "chihat/base/sha1.hpp"

#include <boost/uuid/detail/sha1.hpp>

namespace chihat {

// Pimpl so that Boost stays out of the public header (and its API, which changed its digest type
// in later Boost releases, is used in this one file only).
struct Sha1::Engine {
  boost::uuids::detail::sha1 sha;
};

Sha1::Sha1() : engine_(std::make_unique<Engine>()) {}
Sha1::~Sha1() = default;
Sha1::Sha1(const Sha1& other) : engine_(std::make_unique<Engine>(*other.engine_)) {}
Sha1& Sha1::operator=(const Sha1& other) {
  if (this != &other) *engine_ = *other.engine_;
  return *this;
}

void Sha1::update(std::span<const std::byte> bytes) {
  if (!bytes.empty()) engine_->sha.process_bytes(bytes.data(), bytes.size());
}

void Sha1::update(std::string_view bytes) {
  if (!bytes.empty()) engine_->sha.process_bytes(bytes.data(), bytes.size());
}

Sha1Digest Sha1::finish() {
  boost::uuids::detail::sha1::digest_type words;
  engine_->sha.get_digest(words);
  engine_->sha.reset();
  Sha1Digest out{};
  // Boost 1.81 returns the five 32-bit state words; the standard digest is their big-endian bytes.
  for (int i = 0; i < 5; ++i) {
    for (int j = 0; j < 4; ++j) out[4 * i + j] = static_cast<std::uint8_t>(words[i] >> (24 - 8 * j));
  }
  return out;
}

std::string to_hex(std::span<const std::uint8_t> bytes) {
  static constexpr char kDigits[] = "0123456789abcdef";
  std::string s;
  s.reserve(2 * bytes.size());
  for (std::uint8_t b : bytes) {
    s.push_back(kDigits[b >> 4]);
    s.push_back(kDigits[b & 15]);
  }
  return s;
}

Sha1Digest sha1(std::span<const std::byte> bytes) {
  Sha1 h;
  h.update(bytes);
  return h.finish();
}

std::string sha1_hex(std::string_view bytes) {
  Sha1 h;
  h.update(bytes);
  return to_hex(h.finish());
}

}  // namespace chihat
