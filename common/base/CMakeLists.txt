# chihat::base — values and helpers every layer uses: Vec3, Result/Error, text parsing, hashing,
# little-endian byte I/O, atomic file writes. Depends on nothing of chihat.
# Boost.Endian is used by the public byte_io.hpp; Boost.UUID's SHA-1 only inside sha1.cpp; OpenSSL's
# libcrypto (HMAC-SHA-256) only inside hmac.cpp.
chihat_core_library(base
  SOURCES
  src/result.cpp
  src/sha1.cpp
  src/atomic_file.cpp
  src/hmac.cpp
  src/regular_file.cpp
  PUBLIC Threads::Threads Boost::headers
  PRIVATE OpenSSL::Crypto
)
