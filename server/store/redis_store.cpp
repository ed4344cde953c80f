#include "store/redis_store.hpp"

#include <unistd.h>

#include <charconv>
#include <random>
#include <utility>

#include "chihat/base/sha1.hpp"
#include "chihat/wire/model_id.hpp"
#include "core/catalog_record.hpp"
#include "core/catalog_store.hpp"

namespace chihat::server {

namespace {

constexpr std::string_view kPrefix = "chihat:v1:";
const std::string kCatalogKey = std::string(kPrefix) + "catalog";
const std::string kRevisionKey = std::string(kPrefix) + "catalog:revision";
std::string record_key(const std::string& digest) { return std::string(kPrefix) + "record:" + digest; }
std::string band_key(const std::string& name) { return std::string(kPrefix) + "band:" + name; }
std::string lease_key(const std::string& name) { return std::string(kPrefix) + "lease:" + name; }

// KEYS[1] catalog hash, KEYS[2] revision counter; ARGV[1] id, ARGV[2] the revision the writer
// saw, ARGV[3] "<sha1>" or "-", ARGV[4] the highest revision the writer knows (a Redis restarted
// without its data restarts the counter, which must not give out a revision again).
// {1, new revision} or {0, the revision found}.
constexpr std::string_view kWriteScript = R"lua(
local cur = redis.call('HGET', KEYS[1], ARGV[1])
local known = 0
if cur then known = tonumber(string.match(cur, '^(%d+)')) end
if cur and known ~= tonumber(ARGV[2]) then return {0, known} end
local rev = redis.call('INCR', KEYS[2])
if rev <= tonumber(ARGV[4]) then
  rev = tonumber(ARGV[4]) + 1
  redis.call('SET', KEYS[2], rev)
end
redis.call('HSET', KEYS[1], ARGV[1], rev .. ' ' .. ARGV[3])
return {1, rev}
)lua";

// KEYS[1] the lease; ARGV[1] this process's token: deleted only if still ours.
constexpr std::string_view kReleaseScript = R"lua(
if redis.call('GET', KEYS[1]) == ARGV[1] then return redis.call('DEL', KEYS[1]) end
return 0
)lua";

constexpr std::string_view kBandTtlSeconds = "2592000";  // 30 days

bool parse_u64(std::string_view text, std::uint64_t& out) {
  auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), out);
  return ec == std::errc() && end == text.data() + text.size() && !text.empty();
}

bool is_hex_digest(std::string_view s) {
  if (s.size() != 40) return false;
  for (char c : s) {
    if (!((c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'))) return false;
  }
  return true;
}

std::string make_token() {
  std::random_device rd;
  char host[64] = {};
  gethostname(host, sizeof host - 1);
  return std::string(host) + "-" + std::to_string(::getpid()) + "-" + std::to_string(rd()) + std::to_string(rd());
}

}  // namespace

RedisStore::RedisStore(RedisEndpoint endpoint, RedisStoreOptions options, Log log)
    : options_(options), log_(std::move(log)), client_(std::move(endpoint), options.client), token_(make_token()) {}

RedisStore::~RedisStore() { stop(); }

Result<RedisReply> RedisStore::run(const std::vector<std::string_view>& args) {
  auto reply = client_.command(args);
  const bool up = reply.ok();
  if (!up) errors_.fetch_add(1);
  // One line per change of state, not one per failed command.
  if (was_up_.exchange(up) != up && log_) {
    log_(!up, up ? "shared store " + client_.endpoint().describe() + " reachable again"
                 : "shared store unreachable: " + reply.error().message +
                       "; streams go on from local tiers, writes answer 503 until it returns");
  }
  return reply;
}

WriteResult RedisStore::store(std::string_view id, const Model* model, std::uint64_t expected) {
  auto unavailable = [&](const std::string& why) {
    return WriteResult{WriteOutcome::kUnavailable, false, 0, "the shared store cannot take the write: " + why};
  };
  std::string digest = "-";
  if (model) {
    const std::string record = encode_catalog_record(*model);
    digest = sha1_hex(record);
    auto set = run({"SET", record_key(digest), record});
    if (!set) return unavailable(set.error().message);
    if (set->is_error()) return unavailable(set->text);
  }
  const std::string seen = std::to_string(expected);
  const std::string highest = std::to_string(catalog_ ? catalog_->highest_revision() : expected);
  auto reply = run({"EVAL", kWriteScript, "2", kCatalogKey, kRevisionKey, id, seen, digest, highest});
  if (!reply) return unavailable(reply.error().message);
  if (reply->type != RedisReply::Type::kArray || reply->elements.size() != 2) {
    return unavailable(reply->is_error() ? reply->text : "unexpected reply to the write script");
  }
  const long long done = reply->elements[0].integer, revision = reply->elements[1].integer;
  if (done != 1) {
    return {WriteOutcome::kConflict, false, 0,
            "model '" + std::string(id) + "' was written meanwhile by another replica (revision " +
                std::to_string(revision) + ", this one had seen " + seen + "); retry"};
  }
  return {WriteOutcome::kDone, false, static_cast<std::uint64_t>(revision), {}};
}

std::optional<std::string> RedisStore::load(const std::string& name) {
  auto reply = run({"GET", band_key(name)});
  if (!reply || reply->type != RedisReply::Type::kString) return std::nullopt;
  return std::move(reply->text);
}

void RedisStore::save(const std::string& name, std::string_view bytes) {
  // A time to live marks band entries as evictable: under `maxmemory-policy volatile-lru` Redis
  // evicts them (recomputable) and never the catalog's keys, which have none.
  (void)run({"SET", band_key(name), bytes, "EX", kBandTtlSeconds});
}

SharedBandStore::Lease RedisStore::try_lease(const std::string& name) {
  const std::string ms = std::to_string(options_.lease.count());
  auto reply = run({"SET", lease_key(name), token_, "NX", "PX", ms});
  if (!reply || reply->is_error()) return Lease::kUnavailable;
  return reply->type == RedisReply::Type::kStatus ? Lease::kTaken : Lease::kHeldElsewhere;
}

void RedisStore::release(const std::string& name) {
  (void)run({"EVAL", kReleaseScript, "1", lease_key(name), token_});
}

std::string RedisStore::ping() {
  auto reply = run({"PING"});
  if (!reply) return reply.error().message;
  if (reply->is_error()) return "redis " + client_.endpoint().describe() + ": PING: " + reply->text;
  return {};
}

SharedStoreStatus RedisStore::status() const {
  SharedStoreStatus s;
  s.configured = true;
  s.up = client_.up();
  s.errors = errors_.load();
  s.catalog_changes = applied_.load();
  s.endpoint = client_.endpoint().describe();
  return s;
}

bool RedisStore::follow(ModelCatalog& catalog, CoefficientCache& cache, const MeshLimits& limits, int max_band,
                        std::function<void(ModelPtr)> on_model, std::function<void(ModelPtr)> on_gone) {
  catalog_ = &catalog;
  cache_ = &cache;
  limits_ = limits;
  max_band_ = max_band;
  on_model_ = std::move(on_model);
  on_gone_ = std::move(on_gone);
  const bool ok = sync_once();
  thread_ = std::thread([this] {
    std::unique_lock lock(stop_mutex_);
    while (!stop_cv_.wait_for(lock, options_.poll_interval, [this] { return stopping_; })) {
      lock.unlock();
      sync_once();
      lock.lock();
    }
  });
  return ok;
}

void RedisStore::stop() {
  {
    std::lock_guard lock(stop_mutex_);
    stopping_ = true;
  }
  stop_cv_.notify_all();
  if (thread_.joinable()) thread_.join();
}

bool RedisStore::sync_once() {
  auto counter = run({"GET", kRevisionKey});
  if (!counter) return false;
  std::uint64_t revision = 0;
  if (counter->type == RedisReply::Type::kString && !parse_u64(counter->text, revision)) return false;
  if (static_cast<long long>(revision) == seen_revision_) return true;
  auto all = run({"HGETALL", kCatalogKey});
  if (!all || all->type != RedisReply::Type::kArray) return false;
  for (std::size_t i = 0; i + 1 < all->elements.size(); i += 2) {
    const std::string& id = all->elements[i].text;
    const std::string& value = all->elements[i + 1].text;
    const auto space = value.find(' ');
    std::uint64_t entry = 0;
    if (!wire::is_valid_model_id(id) || space == std::string::npos || !parse_u64(value.substr(0, space), entry)) {
      if (log_ && refused_.emplace(id.substr(0, 64), 0).second) log_(true, "shared catalog: malformed entry skipped");
      continue;
    }
    if (entry <= catalog_->revision(id)) continue;
    if (auto it = refused_.find(id); it != refused_.end() && it->second == entry) continue;
    const std::string digest = value.substr(space + 1);
    // The model this entry deletes or replaces, if any, for on_gone once the entry is applied.
    const ModelPtr before = catalog_->find(id);
    if (digest == "-") {
      if (catalog_->apply(id, nullptr, entry)) {
        applied_.fetch_add(1);
        if (before && on_gone_) on_gone_(before);
      }
      continue;
    }
    auto refuse = [&](const std::string& why) {
      refused_[id] = entry;
      if (log_) log_(true, "shared catalog: model " + id + " revision " + std::to_string(entry) + " skipped: " + why);
    };
    if (!is_hex_digest(digest)) {
      refuse("malformed record digest");
      continue;
    }
    auto blob = run({"GET", record_key(digest)});
    if (!blob) return false;  // unreachable: the next round starts again
    if (blob->type != RedisReply::Type::kString) {
      refuse("record " + digest + " missing");
      continue;
    }
    if (sha1_hex(blob->text) != digest) {
      refuse("record " + digest + " does not match its digest (damaged)");
      continue;
    }
    MeshLimits record_limits = limits_;
    record_limits.max_file_bytes = std::size_t{1} << 40;  // the counts are checked against limits_
    auto record = decode_catalog_record(blob->text, record_limits);
    if (!record || record->id != id || record->deleted) {
      refuse(record ? "record of another id" : record.error().message);
      continue;
    }
    auto model = model_from_record(std::move(*record), *cache_, max_band_);
    if (!model) {
      refuse(model.error().message);
      continue;
    }
    if (catalog_->apply(id, *model, entry)) {
      applied_.fetch_add(1);
      if (before && on_gone_) on_gone_(before);
      if (on_model_) on_model_(*model);
    }
  }
  seen_revision_ = static_cast<long long>(revision);
  return true;
}

}  // namespace chihat::server
