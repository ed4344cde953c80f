#include "net/server.hpp"

#include <csignal>
#include <cstdlib>
#include <thread>
#include <vector>

#include <boost/asio/io_context.hpp>
#include <boost/asio/signal_set.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/strand.hpp>
#include <boost/beast/http/error.hpp>
#include <boost/beast/websocket/error.hpp>
#include <spdlog/spdlog.h>

#include "net/http_session.hpp"
#include "net/net.hpp"

namespace chihat::server {

namespace detail {

std::uint64_t SessionRegistry::add(std::weak_ptr<Session> session) {
  std::lock_guard lock(mutex_);
  const std::uint64_t id = next_id_++;
  sessions_.emplace(id, std::move(session));
  return id;
}

void SessionRegistry::remove(std::uint64_t id) {
  std::lock_guard lock(mutex_);
  sessions_.erase(id);
}

std::vector<std::shared_ptr<Session>> SessionRegistry::live() const {
  std::vector<std::shared_ptr<Session>> out;
  std::lock_guard lock(mutex_);
  out.reserve(sessions_.size());
  for (const auto& [id, weak] : sessions_) {
    if (auto s = weak.lock()) out.push_back(std::move(s));
  }
  return out;
}

std::size_t SessionRegistry::size() const {
  std::lock_guard lock(mutex_);
  return sessions_.size();
}

void fail(beast::error_code ec, const char* what, const std::string& peer) {
  if (ec == net::error::operation_aborted || ec == beast::websocket::error::closed ||
      ec == beast::http::error::end_of_stream || ec == net::error::eof || ec == net::error::connection_reset ||
      ec == net::error::broken_pipe || ec == beast::error::timeout) {
    spdlog::debug("{}: {}: {}", peer, what, ec.message());
    return;
  }
  spdlog::debug("{}: {} failed: {}", peer, what, ec.message());
}

}  // namespace detail

using namespace detail;

struct Server::Impl {
  Impl(Service& s, ListenOptions o)
      : service(s),
        options(std::move(o)),
        context(s),
        acceptor(net::make_strand(ioc)),
        signals(ioc),
        drain_timer(ioc) {}

  void do_accept() {
    acceptor.async_accept(net::make_strand(ioc), [this](beast::error_code ec, tcp::socket socket) {
      if (ec) {
        if (ec != net::error::operation_aborted) spdlog::warn("accept: {}", ec.message());
        // A transient failure (out of descriptors) must not end the listener; back off briefly
        // instead of spinning.
        if (acceptor.is_open() && !context.shutting_down) {
          accept_retry = std::make_unique<net::steady_timer>(acceptor.get_executor(), std::chrono::milliseconds(50));
          accept_retry->async_wait([this](beast::error_code) {
            if (acceptor.is_open()) do_accept();
          });
        }
        return;
      }
      service.metrics().connections_total.fetch_add(1);
      std::make_shared<HttpSession>(std::move(socket), context)->run();
      do_accept();
    });
  }

  void begin_shutdown() {
    if (context.shutting_down.exchange(true)) return;
    spdlog::info("shutting down: draining {} connection(s), {} stream(s) open", context.sessions.size(),
                 service.metrics().streams_open.load());
    service.begin_draining();
    beast::error_code ignored;
    acceptor.close(ignored);
    // Queued jobs are dropped: nobody will wait for their answers.
    service.pool().stop();
    for (auto& session : context.sessions.live()) session->shutdown();
    drain_deadline = std::chrono::steady_clock::now() + service.limits().shutdown_timeout;
    poll_drain();
  }

  void poll_drain() {
    if (context.sessions.size() == 0) {
      spdlog::info("all connections closed");
      beast::error_code ignored;
      signals.cancel(ignored);
      ioc.stop();
      return;
    }
    if (std::chrono::steady_clock::now() >= drain_deadline) {
      spdlog::warn("drain timeout: closing {} connection(s)", context.sessions.size());
      for (auto& session : context.sessions.live()) session->force_close();
      // Give the cut sockets' handlers one pass to run, then stop regardless.
      drain_timer.expires_after(std::chrono::milliseconds(100));
      drain_timer.async_wait([this](beast::error_code) { ioc.stop(); });
      return;
    }
    drain_timer.expires_after(std::chrono::milliseconds(20));
    drain_timer.async_wait([this](beast::error_code ec) {
      if (!ec) poll_drain();
    });
  }

  Service& service;
  ListenOptions options;
  NetContext context;   // before ioc: sessions destroyed with the ioc's handlers still use it
  net::io_context ioc;
  tcp::acceptor acceptor;
  net::signal_set signals;
  net::steady_timer drain_timer;
  std::unique_ptr<net::steady_timer> accept_retry;
  std::chrono::steady_clock::time_point drain_deadline{};
  std::uint16_t bound_port = 0;
  bool abandoned = false;
  bool computations_joined = false;
};

Server::Server(Service& service, ListenOptions options) : impl_(std::make_unique<Impl>(service, std::move(options))) {}

Server::~Server() {
  // Jobs still queued or running hold sessions that post to the io_context: they must be gone
  // before it is destroyed.
  if (!impl_->computations_joined) {
    impl_->service.pool().stop();
    if (!impl_->service.pool().join_for(impl_->service.limits().shutdown_timeout)) {
      spdlog::warn("computations still running at destruction; waiting for them");
    }
  }
}

Result<bool> Server::start() {
  beast::error_code ec;
  const auto address = net::ip::make_address(impl_->options.address, ec);
  if (ec) return make_error(ErrorCode::kInvalidArgument, "listen address '" + impl_->options.address + "': " + ec.message());
  const tcp::endpoint endpoint{address, impl_->options.port};
  auto& acceptor = impl_->acceptor;
  acceptor.open(endpoint.protocol(), ec);
  if (!ec) acceptor.set_option(net::socket_base::reuse_address(true), ec);
  if (!ec) acceptor.bind(endpoint, ec);
  if (!ec) acceptor.listen(net::socket_base::max_listen_connections, ec);
  if (ec) {
    return make_error(ErrorCode::kIo, "cannot listen on " + impl_->options.address + ":" +
                                          std::to_string(impl_->options.port) + ": " + ec.message());
  }
  impl_->bound_port = acceptor.local_endpoint().port();
  if (impl_->options.handle_signals) {
    impl_->signals.add(SIGINT);
    impl_->signals.add(SIGTERM);
    wait_for_signal();
  }
  net::post(acceptor.get_executor(), [this] { impl_->do_accept(); });
  return true;
}

void Server::wait_for_signal() {
  impl_->signals.async_wait([this](beast::error_code ec, int signal) {
    if (ec) return;
    const char* name = signal == SIGINT ? "SIGINT" : "SIGTERM";
    if (impl_->context.shutting_down) {
      // A second signal: the operator does not want to wait for the drain.
      spdlog::warn("received {} again: exiting now", name);
      spdlog::shutdown();
      std::_Exit(1);
    }
    spdlog::info("received {}", name);
    request_shutdown();
    wait_for_signal();
  });
}

std::uint16_t Server::port() const { return impl_->bound_port; }
const std::string& Server::address() const { return impl_->options.address; }

void Server::run() {
  std::vector<std::thread> extra;
  const int threads = std::max(impl_->options.io_threads, 1);
  for (int i = 1; i < threads; ++i) extra.emplace_back([this] { impl_->ioc.run(); });
  impl_->ioc.run();
  for (auto& t : extra) t.join();
  // The sessions are closed; what remains are computations that cannot be interrupted.
  impl_->service.pool().stop();
  impl_->abandoned = !impl_->service.pool().join_for(impl_->service.limits().shutdown_timeout);
  impl_->computations_joined = !impl_->abandoned;
  if (impl_->abandoned) {
    spdlog::warn("abandoning {} running computation(s)", impl_->service.pool().running());
  }
}

void Server::request_shutdown() {
  // On the acceptor's strand: closing it must not race an accept completing on another thread.
  net::post(impl_->acceptor.get_executor(), [this] { impl_->begin_shutdown(); });
}

bool Server::abandoned_computations() const { return impl_->abandoned; }

}  // namespace chihat::server
