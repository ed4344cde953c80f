// Fixture of LayeringCheck.CatchesUpwardInclude: base may include nothing of chihat above it.
#include "chihat/mesh/mesh.hpp"
