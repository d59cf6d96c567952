#pragma once
// A GigE Vision camera's liveness, asked directly over GVCP: one READREG of the bootstrap
// version register from a socket of our own. Aravis notices a vanished camera only when a
// register access has timed out five times (2.5 s measured here) or its heartbeat fails
// (7.5 s); a connected UDP socket learns at once that a process on loopback is gone (the
// kernel's port-unreachable) and a pulled cable shows as silence within `timeout_ms`.
#include <string>

namespace scanpipe {

enum class Liveness { answering, refused, silent };

// `address` is the camera's IPv4 address; GVCP's port is 3956.
Liveness probe_gvcp(const std::string& address, int timeout_ms);

}  // namespace scanpipe
