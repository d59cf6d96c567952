#include "acquire/gvcp.hpp"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <array>
#include <cerrno>
#include <chrono>
#include <cstdint>

namespace scanpipe {

namespace {
constexpr std::uint16_t gvcp_port = 3956;
constexpr std::uint16_t readreg_cmd = 0x0080, readreg_ack = 0x0081;

struct Socket {
  int fd = -1;
  ~Socket() {
    if (fd >= 0) ::close(fd);
  }
};
}  // namespace

Liveness probe_gvcp(const std::string& address, int timeout_ms) {
  sockaddr_in to{};
  to.sin_family = AF_INET;
  to.sin_port = htons(gvcp_port);
  if (inet_pton(AF_INET, address.c_str(), &to.sin_addr) != 1) return Liveness::silent;
  Socket s{::socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0)};
  if (s.fd < 0 || ::connect(s.fd, reinterpret_cast<const sockaddr*>(&to), sizeof to) != 0) return Liveness::silent;
  // GVCP command header (big endian): key 0x42, flags (0x01: acknowledge), command,
  // payload length, request id; then the register address (0x0000: version).
  const std::uint16_t req_id = 0x5350;  // any non-zero id; the answer echoes it
  const std::array<std::uint8_t, 12> cmd{0x42, 0x01, readreg_cmd >> 8, readreg_cmd & 0xff, 0, 4, req_id >> 8, req_id & 0xff, 0, 0, 0, 0};
  if (::send(s.fd, cmd.data(), cmd.size(), 0) < 0) return errno == ECONNREFUSED ? Liveness::refused : Liveness::silent;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
  for (;;) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now()).count();
    if (left <= 0) return Liveness::silent;
    pollfd p{s.fd, POLLIN, 0};
    if (::poll(&p, 1, static_cast<int>(left)) <= 0) continue;
    std::array<std::uint8_t, 64> ack{};
    const ssize_t n = ::recv(s.fd, ack.data(), ack.size(), 0);
    if (n < 0) {
      if (errno == ECONNREFUSED) return Liveness::refused;
      continue;
    }
    // Any acknowledge of our request, whatever its status (access denied included), is
    // a camera that answers.
    if (n >= 8 && ((ack[2] << 8) | ack[3]) == readreg_ack && ((ack[6] << 8) | ack[7]) == req_id) return Liveness::answering;
  }
}

}  // namespace scanpipe
