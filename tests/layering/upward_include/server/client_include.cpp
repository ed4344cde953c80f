// Fixture of LayeringCheck.CatchesUpwardInclude: the server never includes the client.
#include "chihat/client/stream_client.hpp"
