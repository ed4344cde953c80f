#include "store/redis_client.hpp"

#include <hiredis/hiredis.h>

#include <charconv>
#include <utility>

namespace chihat::server {

namespace {

timeval to_timeval(std::chrono::milliseconds ms) {
  timeval tv{};
  tv.tv_sec = static_cast<time_t>(ms.count() / 1000);
  tv.tv_usec = static_cast<suseconds_t>((ms.count() % 1000) * 1000);
  return tv;
}

bool parse_int(std::string_view text, int lo, int hi, int& out) {
  if (text.empty()) return false;
  auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), out);
  return ec == std::errc() && end == text.data() + text.size() && out >= lo && out <= hi;
}

RedisReply copy_reply(const redisReply* r) {
  RedisReply out;
  switch (r->type) {
    case REDIS_REPLY_STRING:
      out.type = RedisReply::Type::kString;
      out.text.assign(r->str, r->len);
      break;
    case REDIS_REPLY_STATUS:
      out.type = RedisReply::Type::kStatus;
      out.text.assign(r->str, r->len);
      break;
    case REDIS_REPLY_ERROR:
      out.type = RedisReply::Type::kError;
      out.text.assign(r->str, r->len);
      break;
    case REDIS_REPLY_INTEGER:
      out.type = RedisReply::Type::kInteger;
      out.integer = r->integer;
      break;
    case REDIS_REPLY_ARRAY:
      out.type = RedisReply::Type::kArray;
      out.elements.reserve(r->elements);
      for (std::size_t i = 0; i < r->elements; ++i) out.elements.push_back(copy_reply(r->element[i]));
      break;
    default:
      out.type = RedisReply::Type::kNil;
  }
  return out;
}

}  // namespace

std::string RedisEndpoint::describe() const {
  if (!socket_path.empty()) return "unix://" + socket_path + "?db=" + std::to_string(db);
  return "redis://" + host + ":" + std::to_string(port) + "/" + std::to_string(db);
}

Result<RedisEndpoint> parse_redis_url(std::string_view url) {
  auto bad = [&](const std::string& why) {
    return make_error(ErrorCode::kInvalidArgument,
                      "redis URL '" + std::string(url.substr(0, 200)) + "': " + why +
                          " (expected redis://HOST:PORT[/DB] or unix:///path/to.sock[?db=DB])");
  };
  RedisEndpoint e;
  constexpr std::string_view kUnix = "unix://", kTcp = "redis://";
  if (url.starts_with(kUnix)) {
    std::string_view rest = url.substr(kUnix.size());
    if (auto q = rest.find('?'); q != std::string_view::npos) {
      const std::string_view query = rest.substr(q + 1);
      rest = rest.substr(0, q);
      if (!query.starts_with("db=") || !parse_int(query.substr(3), 0, 15, e.db)) return bad("the query must be db=0..15");
    }
    if (!rest.starts_with('/') || rest.size() < 2) return bad("the socket path must be absolute");
    e.socket_path = std::string(rest);
    return e;
  }
  if (!url.starts_with(kTcp)) return bad("unknown scheme");
  std::string_view rest = url.substr(kTcp.size());
  if (auto slash = rest.find('/'); slash != std::string_view::npos) {
    if (!parse_int(rest.substr(slash + 1), 0, 15, e.db)) return bad("the database must be 0..15");
    rest = rest.substr(0, slash);
  }
  const auto colon = rest.rfind(':');
  if (colon == std::string_view::npos) return bad("missing :PORT");
  if (!parse_int(rest.substr(colon + 1), 1, 65535, e.port)) return bad("the port must be 1..65535");
  e.host = std::string(rest.substr(0, colon));
  if (e.host.empty()) return bad("missing HOST");
  for (char c : e.host) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '.' || c == '-';
    if (!ok) return bad("HOST must be a name or an IPv4 address");
  }
  return e;
}

struct RedisClient::Connection {
  std::mutex mutex;  // one command at a time on this connection
  redisContext* context = nullptr;
  bool failed = false;
  std::chrono::steady_clock::time_point last_failure{};
  ~Connection() {
    if (context) redisFree(context);
  }
  void drop() {
    if (context) redisFree(context);
    context = nullptr;
    failed = true;
    last_failure = std::chrono::steady_clock::now();
  }
};

RedisClient::RedisClient(RedisEndpoint endpoint, RedisClientOptions options)
    : endpoint_(std::move(endpoint)), options_(options) {
  const int n = std::max(1, options_.pool_size);
  for (int i = 0; i < n; ++i) pool_.push_back(std::make_unique<Connection>());
}

RedisClient::~RedisClient() = default;

RedisClient::Connection& RedisClient::acquire() {
  // Callers lock the connection returned; a free one is preferred.
  const unsigned start = next_.fetch_add(1);
  for (std::size_t i = 0; i < pool_.size(); ++i) {
    Connection& c = *pool_[(start + i) % pool_.size()];
    if (c.mutex.try_lock()) return c;
  }
  Connection& c = *pool_[start % pool_.size()];
  c.mutex.lock();
  return c;
}

Result<RedisReply> RedisClient::command(const std::vector<std::string_view>& args) {
  Connection& c = acquire();
  std::lock_guard lock(c.mutex, std::adopt_lock);
  std::vector<const char*> argv;
  std::vector<std::size_t> lengths;
  for (std::string_view a : args) {
    argv.push_back(a.data());
    lengths.push_back(a.size());
  }
  auto fail = [&](const std::string& what) {
    up_.store(false);
    return make_error(ErrorCode::kIo, "redis " + endpoint_.describe() + ": " + what);
  };
  // A connection that worked before may have been closed by a Redis restart: its first command
  // fails on the dead socket, and is sent once more on a fresh connection.
  for (int attempt = 0; attempt < 2; ++attempt) {
    const bool fresh = c.context == nullptr;
    if (fresh) {
      if (attempt == 0 && c.failed &&
          std::chrono::steady_clock::now() - c.last_failure < options_.reconnect_interval) {
        return fail("unreachable (retrying every " + std::to_string(options_.reconnect_interval.count()) + " ms)");
      }
      const timeval connect = to_timeval(options_.connect_timeout);
      c.context = endpoint_.socket_path.empty() ? redisConnectWithTimeout(endpoint_.host.c_str(), endpoint_.port, connect)
                                                : redisConnectUnixWithTimeout(endpoint_.socket_path.c_str(), connect);
      if (!c.context || c.context->err) {
        const std::string why = c.context ? c.context->errstr : "out of memory";
        c.drop();
        return fail("cannot connect: " + why);
      }
      redisSetTimeout(c.context, to_timeval(options_.command_timeout));
      if (endpoint_.socket_path.empty()) redisEnableKeepAlive(c.context);
      if (endpoint_.db != 0) {
        const std::string db = std::to_string(endpoint_.db);
        const char* select[] = {"SELECT", db.c_str()};
        const std::size_t select_lengths[] = {6, db.size()};
        auto* r = static_cast<redisReply*>(redisCommandArgv(c.context, 2, select, select_lengths));
        const bool ok = r && r->type == REDIS_REPLY_STATUS;
        const std::string why = r ? (r->type == REDIS_REPLY_ERROR ? std::string(r->str, r->len) : "") : c.context->errstr;
        if (r) freeReplyObject(r);
        if (!ok) {
          c.drop();
          return fail("SELECT " + db + " failed: " + why);
        }
      }
      c.failed = false;
    }
    auto* r = static_cast<redisReply*>(
        redisCommandArgv(c.context, static_cast<int>(argv.size()), argv.data(), lengths.data()));
    if (!r) {
      const std::string why = c.context->errstr;
      c.drop();
      if (!fresh) continue;
      return fail(why.empty() ? "connection lost" : why);
    }
    RedisReply out = copy_reply(r);
    freeReplyObject(r);
    up_.store(true);
    return out;
  }
  return fail("connection lost");
}

}  // namespace chihat::server
