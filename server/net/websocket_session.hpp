#pragma once
// WebSocketSession: one chihat.v1 WebSocket, multiplexing the client's band streams.
//
// Each stream computes one band at a time on the computation threads (the first band leaves as
// soon as it is found or computed, never after the whole range), encodes and serializes it
// there, and hands the bytes back to this session's strand, which queues them for the socket.
// Back-pressure: a stream asks for its next band only while the connection's send queue holds
// less than send_queue_bytes, so a slow reader slows its streams instead of growing memory; a
// client whose socket accepts nothing for send_stall_timeout is dropped; control replies that
// would push the queue past twice the bound drop it too. max_bytes_per_second (client's, capped
// by the server's) spaces a stream's bands in time.
//
// Every stream ends with exactly one EndOfStream or one Error carrying its id. Malformed
// frames get an Error{PROTOCOL} and the session goes on (after kMaxProtocolErrors it closes
// with 1008); frames over max_client_message_bytes close it with 1009 (Beast's message_too_big).
// On shutdown the streams are abandoned and the socket closes with 1001 (going away).
// Internal to server/net.

#include <chrono>
#include <cstdint>
#include <deque>
#include <map>
#include <memory>
#include <optional>
#include <string>

#include <boost/asio/steady_timer.hpp>
#include <boost/beast/core/flat_buffer.hpp>
#include <boost/beast/core/tcp_stream.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>

#include "chihat/v1/chihat.pb.h"
#include "chihat/wire/wire.hpp"
#include "core/http_api.hpp"
#include "core/model_wire.hpp"
#include "net/net.hpp"

namespace chihat::server::detail {

// Malformed frames tolerated per connection before it is closed with 1008 (policy violation).
inline constexpr int kMaxProtocolErrors = 16;
// How often the stall watchdog looks at the write in flight.
inline constexpr std::chrono::milliseconds kWatchdogPeriod{500};

class WebSocketSession : public Session, public std::enable_shared_from_this<WebSocketSession> {
 public:
  WebSocketSession(tcp::socket&& socket, NetContext& context, std::string peer);
  ~WebSocketSession() override;

  // Completes the upgrade of `request` (already checked by check_upgrade).
  void run(Request request);
  void shutdown() override;
  void force_close() override;

 private:
  // What a stream's computation jobs share with the strand. `resolved` is touched only by the
  // jobs, which run one at a time per stream.
  struct StreamWork {
    ModelPtr model;
    Selection selection;
    BandEncoding encoding = kDefaultBandEncoding;
    std::atomic<bool> cancelled{false};
    std::optional<ResolvedSource> resolved;
  };
  struct Stream {
    std::shared_ptr<StreamWork> work;
    int next_band = 0;
    int last_band = 0;
    std::uint64_t bytes_per_second = 0;  // 0: unlimited
    bool computing = false;
    bool waiting_for_queue = false;
    std::uint32_t bands_sent = 0;
    std::uint64_t payload_bytes = 0;
    std::chrono::steady_clock::time_point opened{};
    std::chrono::steady_clock::time_point next_send{};  // rate limit
    std::unique_ptr<net::steady_timer> rate_timer;
  };
  struct BandReady {
    std::shared_ptr<const std::string> message;  // serialized ServerMessage
    std::size_t payload_bytes = 0;
  };

  void on_accept(beast::error_code ec);
  void do_read();
  void on_read(beast::error_code ec, std::size_t bytes);
  void handle(const v1::ClientMessage& message);
  void open_stream(const v1::StreamRequest& request);
  void cancel_stream(const v1::CancelStream& request);
  void update_stream(const v1::UpdateStreamRange& request);
  void model_info(const v1::GetModelInfo& request);
  void schedule(std::uint32_t id);
  void start_job(std::uint32_t id, Stream& stream);
  void on_band(std::uint32_t id, const std::shared_ptr<StreamWork>& work, int band, Result<BandReady> ready);
  void finish_stream(std::uint32_t id, bool cancelled);
  void fail_stream(std::uint32_t id, v1::ErrorCode code, const std::string& message);
  void erase_stream(std::map<std::uint32_t, Stream>::iterator it);
  void abandon_streams();
  void protocol_error(const std::string& message);

  void send(std::shared_ptr<const std::string> bytes, bool control);
  void send_error(v1::ErrorCode code, const std::string& message, const std::uint32_t* stream_id = nullptr);
  void do_write();
  void on_write(beast::error_code ec, std::size_t bytes);
  void resume_waiting_streams();
  void start_close(beast::websocket::close_code code, const char* reason);
  void arm_watchdog();
  void drop(const char* why);

  beast::websocket::stream<beast::tcp_stream> ws_;
  beast::flat_buffer buffer_;
  NetContext& context_;
  std::string peer_;
  std::uint64_t registry_id_ = 0;
  net::steady_timer watchdog_;
  std::map<std::uint32_t, Stream> streams_;
  std::deque<std::shared_ptr<const std::string>> queue_;  // front is in flight while writing_
  std::size_t queued_bytes_ = 0;
  bool writing_ = false;
  std::chrono::steady_clock::time_point write_started_{};
  bool accepted_ = false;      // handshake done
  bool open_ = false;          // handshake done, not yet closing
  bool close_pending_ = false; // close frame to send once the write in flight is done
  bool closed_ = false;        // close frame sent or socket cut
  beast::websocket::close_code pending_close_code_ = beast::websocket::close_code::going_away;
  const char* pending_close_reason_ = "";
  int protocol_errors_ = 0;
  std::uint64_t bytes_sent_ = 0;
  std::uint64_t streams_opened_ = 0;
  std::chrono::steady_clock::time_point connected_{};
};

}  // namespace chihat::server::detail
