// The out-of-line part of header-only Boost.URL (see proto/wire/CMakeLists.txt).
#include <boost/url/src.hpp>
