# Every dependency is a Debian 12 package (scripts/setup installs them); nothing is downloaded.
find_package(Threads REQUIRED)
find_package(TBB REQUIRED)
find_package(OpenMesh REQUIRED)
find_package(CLI11 CONFIG REQUIRED)
# Header-only: SHA-1 for content hashes and cache checksums (boost/uuid/detail/sha1.hpp).
find_package(Boost 1.81 REQUIRED)
# OpenSSL 3 (libssl-dev; libcrypto only): HMAC-SHA-256 of keyed band files (chihat/base/hmac.hpp,
# chihat-server --band-key-file), so no cryptography is hand-written here.
find_package(OpenSSL 3.0 REQUIRED)
# The server: logging and JSON (config, HTTP bodies).
find_package(spdlog REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)
if(CHIHAT_BUILD_TESTS)
  find_package(GTest REQUIRED)
endif()
# FFTW 3 (libfftw3-dev): the inverse FFT of the reconstruction and the NUFFT of the full-spectrum
# engine. Debian ships pkg-config files for the serial library only; the threads library (the
# thread-safe planner) sits beside it.
find_package(PkgConfig REQUIRED)
pkg_check_modules(FFTW3 REQUIRED IMPORTED_TARGET fftw3)
find_library(FFTW3_THREADS_LIBRARY NAMES fftw3_threads HINTS ${FFTW3_LIBRARY_DIRS} REQUIRED)
# hiredis 0.14 (libhiredis-dev): chihat-server --redis, replicas sharing a catalog and a band
# store (server/store/). Optional: without it the server is built without --redis.
pkg_check_modules(HIREDIS IMPORTED_TARGET hiredis)

# meshoptimizer (libmeshoptimizer-dev, its CMake config): simplification of levels of detail
# (common/recon/include/chihat/recon/simplify.hpp).
find_package(meshoptimizer CONFIG REQUIRED)

# Draco (libdraco-dev 1.5.5, its CMake config): the exact last level of a stream (a model's mesh,
# Draco-encoded) and the bytes-against-quality comparison (common/mesh/draco_codec.hpp).
find_package(draco CONFIG REQUIRED)
