#pragma once
// The model-id rule shared by server and client: [A-Za-z0-9_-]{1,64}. Ids appear in URLs, file
// names and log lines unescaped, so nothing else is accepted anywhere.
// Thread safety: pure function. Complexity: O(length).

#include <string_view>

namespace chihat::wire {

inline constexpr std::size_t kMaxModelIdLength = 64;

// True for [A-Za-z0-9_-]{1,64}.
bool is_valid_model_id(std::string_view id) noexcept;

}  // namespace chihat::wire
