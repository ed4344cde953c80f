# Every dependency is a Debian 12 package (scripts/setup installs them); nothing is downloaded.
find_package(Threads REQUIRED)
find_package(TBB REQUIRED)
find_package(OpenMesh REQUIRED)
find_package(CLI11 CONFIG REQUIRED)
# Header-only: SHA-1 for content hashes and cache checksums (boost/uuid/detail/sha1.hpp).
find_package(Boost 1.81 REQUIRED)
if(CHIHAT_BUILD_TESTS)
  find_package(GTest REQUIRED)
endif()
