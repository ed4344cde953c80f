#pragma once
// Every header of chihat::wire, for translation units that convert in many places (sessions,
// tests, fuzzers). Each header states its own units, thread safety and complexity.

#include "chihat/wire/band.hpp"
#include "chihat/wire/codes.hpp"
#include "chihat/wire/final_mesh.hpp"
#include "chihat/wire/model_id.hpp"
#include "chihat/wire/model_info.hpp"
#include "chihat/wire/model_summary.hpp"
#include "chihat/wire/selection.hpp"
