#include "chihat/recon/window.hpp"

#include <cmath>
#include <numbers>
#include <string>

namespace chihat {

const char* to_string(Window window) noexcept {
  switch (window) {
    case Window::kNone: return "none";
    case Window::kLanczos: return "lanczos";
    case Window::kGaussian: return "gaussian";
  }
  return "?";
}

Result<Window> parse_window(std::string_view name) {
  for (const Window w : {Window::kNone, Window::kLanczos, Window::kGaussian}) {
    if (name == to_string(w)) return w;
  }
  return make_error(ErrorCode::kInvalidArgument,
                    "unknown window '" + std::string(name) + "' (expected none, lanczos or gaussian)");
}

double default_window_parameter(Window window) noexcept {
  switch (window) {
    case Window::kNone: return 0;
    case Window::kLanczos: return 0.25;
    case Window::kGaussian: return 0.5;
  }
  return 0;
}

double window_weight(Window window, double r, double parameter) noexcept {
  if (parameter <= 0) parameter = default_window_parameter(window);
  switch (window) {
    case Window::kNone: return 1;
    case Window::kLanczos: {
      if (r == 0) return 1;
      const double x = std::numbers::pi * r;
      return std::pow(std::sin(x) / x, parameter);
    }
    case Window::kGaussian: return std::exp(std::log(std::min(parameter, 1.0)) * r * r);
  }
  return 1;
}

}  // namespace chihat
