#pragma once
// WebSocketSession: the socket side of one chihat.v1 WebSocket. The rules (validation, limits,
// rates, band order, cancellation, stream ids) are core/stream_protocol.hpp's StreamProtocol;
// this class only moves bytes: it reads a frame and feeds it to the protocol, then performs the
// actions that come back — queue a frame for the socket, post a band job to the computation
// threads (its result comes back to this strand as an event), arm or cancel a stream's rate
// timer, close, drop.
//
// Write-queue discipline: one write in flight at a time; a close frame follows the frame in
// flight and queued frames behind it are dropped; a client whose socket accepts nothing for
// send_stall_timeout is dropped (the watchdog). Frames over max_client_message_bytes close the
// connection with 1009 (Beast's message_too_big). On shutdown the streams are abandoned and the
// socket closes with 1001 (going away).
// Internal to server/net.

#include <chrono>
#include <cstdint>
#include <deque>
#include <map>
#include <memory>
#include <string>

#include <boost/asio/steady_timer.hpp>
#include <boost/beast/core/flat_buffer.hpp>
#include <boost/beast/core/tcp_stream.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>

#include "core/http_api.hpp"
#include "core/stream_protocol.hpp"
#include "net/net.hpp"

namespace chihat::server::detail {

// How often the stall watchdog looks at the write in flight.
inline constexpr std::chrono::milliseconds kWatchdogPeriod{500};

class WebSocketSession : public Session, public std::enable_shared_from_this<WebSocketSession> {
 public:
  // `slot`: the connection's slot of its address, held until the session ends.
  WebSocketSession(tcp::socket&& socket, NetContext& context, std::string peer, ConnectionSlot slot);
  ~WebSocketSession() override;

  // Completes the upgrade of `request` (already checked by check_upgrade).
  void run(Request request);
  void shutdown() override;
  void force_close() override;

 private:
  void on_accept(beast::error_code ec);
  void do_read();
  void on_read(beast::error_code ec, std::size_t bytes);
  void perform(StreamActions actions);
  void submit(BandJob job);
  void arm_timer(const stream_action::ArmTimer& arm);
  void send(std::shared_ptr<const std::string> bytes);
  void do_write();
  void on_write(beast::error_code ec, std::size_t bytes);
  void start_close(beast::websocket::close_code code, const char* reason);
  void arm_watchdog();
  void cut();
  void drop();

  beast::websocket::stream<beast::tcp_stream> ws_;
  beast::flat_buffer buffer_;
  NetContext& context_;
  std::string peer_;
  ConnectionSlot slot_;
  StreamProtocol protocol_;
  std::uint64_t registry_id_ = 0;
  net::steady_timer watchdog_;
  std::map<std::uint32_t, std::unique_ptr<net::steady_timer>> rate_timers_;  // by stream id
  std::deque<std::shared_ptr<const std::string>> queue_;  // front is in flight while writing_
  bool writing_ = false;
  std::chrono::steady_clock::time_point write_started_{};
  bool accepted_ = false;      // handshake done
  bool close_pending_ = false; // close frame to send once the write in flight is done
  bool closed_ = false;        // close frame sent or socket cut
  beast::websocket::close_code pending_close_code_ = beast::websocket::close_code::going_away;
  const char* pending_close_reason_ = "";
  std::uint64_t bytes_sent_ = 0;
  std::chrono::steady_clock::time_point connected_{};
};

}  // namespace chihat::server::detail
