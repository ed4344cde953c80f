// CoefficientCache (coefficient_cache.hpp): lazy incremental bands, LRU eviction, disk
// persistence, damaged files, single flight under concurrency.
#include "chihat/store/coefficient_cache.hpp"

#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <functional>
#include <latch>
#include <limits>
#include <mutex>
#include <numeric>
#include <random>
#include <thread>

#include "chihat/bands/bands.hpp"
#include "chihat/base/sha1.hpp"
#include "chihat/mesh/content_hash.hpp"
#include "chihat/exact/exact_frame_engine.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "support/temp_dir.hpp"
#include "support/test_support.hpp"

namespace chihat {
namespace {

// A small solid (192 triangles) keeps the tests fast in Debug.
std::shared_ptr<const TriangleMesh> small_mesh() {
  return std::make_shared<const TriangleMesh>(
      test::subdivide4(test::subdivide4(test::make_box({-0.3, 0.1, 0.2}, {0.7, 0.6, 1.4}))));
}

ModelSource source_of(std::shared_ptr<const TriangleMesh> mesh, const Selection& selection = Selection::all()) {
  auto frame = ModelFrame::around(bounding_box(*mesh));
  EXPECT_TRUE(frame);
  auto source = make_model_source(std::move(mesh), *frame, selection);
  EXPECT_TRUE(source) << (source ? "" : source.error().message);
  return std::move(source.value());
}

using test::TempDir;

std::vector<std::filesystem::path> cache_files(const std::filesystem::path& dir) {
  std::vector<std::filesystem::path> out;
  for (const auto& e : std::filesystem::directory_iterator(dir)) out.push_back(e.path());
  std::sort(out.begin(), out.end());
  return out;
}

std::filesystem::path band_file(const std::filesystem::path& dir, const ModelSource& s, int band) {
  return dir / (model_key(s).digest() + "-" + std::to_string(band) + ".chb");
}

// The cache's diagnostics lines, collected from any thread.
struct Diagnostics {
  std::mutex mutex;
  std::vector<std::string> lines;
  std::function<void(std::string_view)> sink() {
    return [this](std::string_view line) {
      std::lock_guard lock(mutex);
      lines.emplace_back(line);
    };
  }
};

TEST(CoefficientCache, ValuesAreTheFourierCoefficientsOfTheSelection) {
  const auto mesh = small_mesh();
  CoefficientCache cache(CacheOptions{});
  const ModelSource whole = source_of(mesh);
  const ModelSource part = source_of(mesh, Selection::range(10, 100));
  for (int b = 0; b <= 3; ++b) {
    const auto ks = band_wavenumbers(b);
    std::vector<std::uint32_t> all(mesh->triangles.size());
    std::iota(all.begin(), all.end(), 0u);
    // A whole model goes through the vectorised frame engine (bit for bit), which agrees with
    // the fan to rounding; so does a selection, closed by cone triangles (close_selection).
    const auto expected = ExactFrameEngine(*mesh, whole.frame, b).coefficients(ks);
    const auto fan = fourier_coefficients(ExactTransform(*mesh, all, whole.frame.centre()), whole.frame, ks);
    auto got = cache.band(whole, b);
    ASSERT_TRUE(got);
    EXPECT_EQ((*got)->band, b);
    EXPECT_EQ((*got)->values, expected);
    const double l = whole.frame.period();
    const double scale = signed_volume(*mesh) / (l * l * l);
    for (std::size_t i = 0; i < ks.size(); ++i) EXPECT_LT(std::abs((*got)->values[i] - fan[i]), 1e-13 * scale);
    const auto expected_part =
        fourier_coefficients(ExactTransform(*mesh, *part.triangles, part.frame.centre()), part.frame, ks);
    auto got_part = cache.band(part, b);
    ASSERT_TRUE(got_part);
    ASSERT_EQ((*got_part)->values.size(), expected_part.size());
    for (std::size_t i = 0; i < ks.size(); ++i) {
      EXPECT_LT(std::abs((*got_part)->values[i] - expected_part[i]), 1e-13 * scale);
    }
  }
  EXPECT_NE(model_key(whole), model_key(part));
}

TEST(CoefficientCache, ComputesOnlyMissingBands) {
  const ModelSource s = source_of(small_mesh());
  std::vector<int> computed;
  std::mutex m;
  CacheOptions options;
  options.on_compute = [&](const ModelKey& key, int band) {
    EXPECT_EQ(key, model_key(s));
    std::lock_guard lock(m);
    computed.push_back(band);
  };
  CoefficientCache cache(options);
  std::vector<std::pair<int, BandOrigin>> seen;
  auto first = cache.bands(s, 0, 3, [&](int b, BandOrigin o) { seen.emplace_back(b, o); });
  ASSERT_TRUE(first);
  EXPECT_EQ(first->size(), 4u);
  EXPECT_EQ(computed, (std::vector<int>{0, 1, 2, 3}));
  ASSERT_EQ(seen.size(), 4u);
  EXPECT_EQ(seen[3], std::make_pair(3, BandOrigin::kComputed));
  seen.clear();
  auto second = cache.bands(s, 0, 5, [&](int b, BandOrigin o) { seen.emplace_back(b, o); });
  ASSERT_TRUE(second);
  EXPECT_EQ(computed, (std::vector<int>{0, 1, 2, 3, 4, 5}));
  EXPECT_EQ(seen[0], std::make_pair(0, BandOrigin::kMemory));
  EXPECT_EQ(seen[5], std::make_pair(5, BandOrigin::kComputed));
  for (int b = 0; b <= 3; ++b) EXPECT_EQ((*first)[b], (*second)[b]) << "the same shared values";
  BandOrigin origin{};
  auto again = cache.band(s, 2, &origin);
  ASSERT_TRUE(again);
  EXPECT_EQ(origin, BandOrigin::kMemory);
  const CacheStats st = cache.stats();
  EXPECT_EQ(st.computed_bands, 6u);
  EXPECT_EQ(st.memory_hits, 5u);
  EXPECT_EQ(st.computed_coefficients, cumulative_size(5));
  EXPECT_EQ(st.memory_entries, 6u);
  EXPECT_FALSE(st.disk_enabled);
}

TEST(CoefficientCache, RejectsBadBandsAndSources) {
  const ModelSource s = source_of(small_mesh());
  CoefficientCache cache(CacheOptions{});
  EXPECT_FALSE(cache.band(s, -1));
  EXPECT_FALSE(cache.band(s, kMaxSupportedBand + 1));
  EXPECT_FALSE(cache.bands(s, 3, 2));
  EXPECT_FALSE(cache.bands(s, 0, kMaxSupportedBand + 1));
  ModelSource broken = s;
  broken.triangles = std::make_shared<const std::vector<std::uint32_t>>(std::vector<std::uint32_t>{1, 100000});
  broken.selection_hash = "broken";
  auto r = cache.band(broken, 1);
  ASSERT_FALSE(r);
  EXPECT_EQ(r.error().code, ErrorCode::kInvalidArgument);
  ModelSource no_mesh = s;
  no_mesh.mesh = nullptr;
  no_mesh.content_hash = "none";
  EXPECT_FALSE(cache.band(no_mesh, 0));
  EXPECT_FALSE(make_model_source(nullptr, s.frame));
  EXPECT_FALSE(make_model_source(s.mesh, s.frame, Selection::indices({100000})));
  auto bad = std::make_shared<BandValues>();
  bad->band = 2;
  bad->values.resize(3);
  EXPECT_FALSE(cache.put(model_key(s), bad));
}

TEST(CoefficientCache, KeyNamesEverythingThatChangesTheValues) {
  const auto mesh = small_mesh();
  const ModelSource s = source_of(mesh);
  const ModelKey k = model_key(s);
  EXPECT_EQ(k.text().rfind("chihat-bands v" + std::to_string(kCoefficientCacheFormatVersion) + " mesh=" +
                               content_hash(*mesh) + " centre=",
                           0),
            0u);
  EXPECT_NE(k.text().find(" selection=all"), std::string::npos);
  EXPECT_EQ(k.digest().size(), 40u);
  auto moved_frame = ModelFrame::from(s.frame.centre() + Vec3{0, 0, 1e-9}, s.frame.period());
  auto wider_frame = ModelFrame::from(s.frame.centre(), s.frame.period() * 1.5);
  ASSERT_TRUE(moved_frame && wider_frame);
  ModelSource a = s, b = s;
  a.frame = *moved_frame;
  b.frame = *wider_frame;
  EXPECT_NE(model_key(a).text(), k.text());
  EXPECT_NE(model_key(b).text(), k.text());
  ModelKey old_format = k;
  old_format.format_version = 0;
  EXPECT_NE(old_format.digest(), k.digest());
  EXPECT_NE(model_key(source_of(mesh, Selection::range(0, 5))).digest(), k.digest());
}

TEST(CoefficientCache, EvictsLeastRecentlyUsedUnderASmallBudget) {
  const ModelSource s = source_of(small_mesh());
  // Measure what each band is charged.
  std::vector<std::size_t> charged(6);
  {
    CoefficientCache probe(CacheOptions{});
    std::size_t before = 0;
    for (int b = 0; b <= 5; ++b) {
      ASSERT_TRUE(probe.band(s, b));
      charged[b] = probe.stats().memory_bytes - before;
      before = probe.stats().memory_bytes;
    }
  }
  ASSERT_LT(charged[1], charged[3]);
  CacheOptions options;
  options.memory_budget_bytes = charged[2] + charged[3] + charged[4];
  CoefficientCache cache(options);
  for (int b : {2, 3, 4}) ASSERT_TRUE(cache.band(s, b));
  EXPECT_EQ(cache.stats().memory_evictions, 0u);
  BandOrigin origin{};
  ASSERT_TRUE(cache.band(s, 2, &origin));  // 2 becomes the most recent: LRU order 3, 4, 2
  EXPECT_EQ(origin, BandOrigin::kMemory);
  ASSERT_TRUE(cache.band(s, 1, &origin));  // needs room: evicts 3 only
  EXPECT_EQ(origin, BandOrigin::kComputed);
  EXPECT_EQ(cache.stats().memory_evictions, 1u);
  EXPECT_LE(cache.stats().memory_bytes, options.memory_budget_bytes);
  for (int b : {2, 4, 1}) {
    ASSERT_TRUE(cache.band(s, b, &origin));
    EXPECT_EQ(origin, BandOrigin::kMemory) << b;
  }
  ASSERT_TRUE(cache.band(s, 3, &origin));
  EXPECT_EQ(origin, BandOrigin::kComputed);
  EXPECT_LE(cache.stats().memory_bytes, options.memory_budget_bytes);
  // A band larger than the whole budget is served but not kept.
  CacheOptions tiny;
  tiny.memory_budget_bytes = 100;
  CoefficientCache small(tiny);
  auto big = small.band(s, 5);
  ASSERT_TRUE(big);
  EXPECT_EQ((*big)->values.size(), band_size(5));
  EXPECT_EQ(small.stats().memory_entries, 0u);
}

TEST(CoefficientCache, PersistsOnDiskAcrossInstances) {
  TempDir dir;
  const ModelSource s = source_of(small_mesh());
  CacheOptions options;
  options.disk_directory = dir.path();
  std::vector<BandPtr> first;
  {
    CoefficientCache cache(options);
    EXPECT_TRUE(cache.stats().disk_enabled);
    auto r = cache.bands(s, 0, 4);
    ASSERT_TRUE(r);
    first = *r;
    EXPECT_EQ(cache.stats().disk_writes, 5u);
    EXPECT_EQ(cache.stats().disk_files, 5u);
  }
  EXPECT_EQ(cache_files(dir.path()).size(), 5u) << "one file per band, no temporaries left";
  EXPECT_TRUE(std::filesystem::exists(band_file(dir.path(), s, 3)));
  CoefficientCache reopened(options);
  EXPECT_EQ(reopened.stats().disk_files, 5u);
  std::vector<BandOrigin> origins;
  auto r = reopened.bands(s, 0, 5, [&](int, BandOrigin o) { origins.push_back(o); });
  ASSERT_TRUE(r);
  for (int b = 0; b <= 4; ++b) {
    EXPECT_EQ(origins[b], BandOrigin::kDisk) << b;
    EXPECT_EQ((*r)[b]->values, first[b]->values) << "bit-exact round trip";
  }
  EXPECT_EQ(origins[5], BandOrigin::kComputed);
  const CacheStats st = reopened.stats();
  EXPECT_EQ(st.disk_hits, 5u);
  EXPECT_EQ(st.computed_bands, 1u);
  EXPECT_EQ(st.corrupt_files, 0u);
  // find() never computes.
  CoefficientCache third(options);
  EXPECT_NE(third.find(model_key(s), 5), nullptr);
  EXPECT_EQ(third.find(model_key(s), 6), nullptr);
  EXPECT_EQ(third.stats().computed_bands, 0u);
}

TEST(CoefficientCache, DamagedFilesAreReportedDeletedAndRecomputed) {
  TempDir dir;
  const ModelSource s = source_of(small_mesh());
  CacheOptions options;
  options.disk_directory = dir.path();
  std::vector<BandPtr> good;
  {
    CoefficientCache cache(options);
    auto r = cache.bands(s, 0, 5);
    ASSERT_TRUE(r);
    good = *r;
  }
  auto rewrite = [](const std::filesystem::path& p, auto change) {
    std::ifstream in(p, std::ios::binary);
    std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    in.close();
    change(bytes);
    std::ofstream out(p, std::ios::binary | std::ios::trunc);
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  };
  // Band 1: one bit of a value flipped. Band 2: truncated. Band 3: one header byte (the first
  // band field). Band 4: the magic. Band 5: an extra byte appended.
  rewrite(band_file(dir.path(), s, 1), [](std::string& b) { b[b.size() - 3] ^= 0x10; });
  rewrite(band_file(dir.path(), s, 2), [](std::string& b) { b.resize(b.size() - 17); });
  rewrite(band_file(dir.path(), s, 3), [](std::string& b) { b[52] ^= 0x01; });
  rewrite(band_file(dir.path(), s, 4), [](std::string& b) { b[0] = 'X'; });
  rewrite(band_file(dir.path(), s, 5), [](std::string& b) { b.push_back('\0'); });

  Diagnostics log;
  options.diagnostics = log.sink();
  std::vector<std::string>& messages = log.lines;
  {
    CoefficientCache cache(options);
    std::vector<BandOrigin> origins;
    auto r = cache.bands(s, 0, 5, [&](int, BandOrigin o) { origins.push_back(o); });
    ASSERT_TRUE(r);
    EXPECT_EQ(origins[0], BandOrigin::kDisk);
    for (int b = 1; b <= 5; ++b) {
      EXPECT_EQ(origins[b], BandOrigin::kComputed) << b;
      EXPECT_EQ((*r)[b]->values, good[b]->values) << "recomputed, never the damaged values";
    }
    const CacheStats st = cache.stats();
    EXPECT_EQ(st.corrupt_files, 5u);
    EXPECT_EQ(st.computed_bands, 5u);
    EXPECT_EQ(st.disk_writes, 5u);
  }
  ASSERT_EQ(messages.size(), 5u);
  for (const std::string& line : messages) EXPECT_NE(line.find("damaged file"), std::string::npos) << line;
  EXPECT_NE(messages[0].find("checksum"), std::string::npos) << messages[0];
  EXPECT_NE(messages[1].find("truncated"), std::string::npos) << messages[1];
  // The rewritten files are whole again.
  messages.clear();
  CoefficientCache again(options);
  auto r = again.bands(s, 0, 5);
  ASSERT_TRUE(r);
  EXPECT_EQ(again.stats().disk_hits, 6u);
  EXPECT_EQ(again.stats().corrupt_files, 0u);
  EXPECT_TRUE(messages.empty());
}

// Entries are band files (band_file.hpp). One left by a cache from before that ("CHIHATCB",
// same name) is replaced quietly: reported as outdated, not counted as damage.
TEST(CoefficientCache, RetiredLayoutEntriesAreReplaced) {
  TempDir dir;
  const ModelSource s = source_of(small_mesh());
  {
    std::ofstream out(band_file(dir.path(), s, 2), std::ios::binary);
    out << "CHIHATCB" << std::string(200, '\0');
  }
  Diagnostics log;
  CacheOptions options;
  options.disk_directory = dir.path();
  options.diagnostics = log.sink();
  const std::vector<std::string>& messages = log.lines;
  CoefficientCache cache(options);
  BandOrigin origin = BandOrigin::kMemory;
  auto r = cache.band(s, 2, &origin);
  ASSERT_TRUE(r);
  EXPECT_EQ(origin, BandOrigin::kComputed);
  EXPECT_EQ(cache.stats().corrupt_files, 0u);
  ASSERT_EQ(messages.size(), 1u);
  EXPECT_NE(messages[0].find("outdated file (an entry in the retired CHIHATCB layout); deleted, recomputing"),
            std::string::npos)
      << messages[0];
  std::ifstream in(band_file(dir.path(), s, 2), std::ios::binary);
  std::string magic(8, '\0');
  in.read(magic.data(), 8);
  EXPECT_EQ(magic, "CHIHATBF") << "rewritten as a band file";
}

// A forger's rewrite of a cache entry of band `band`: the real part of its first value set to
// `value`, the SHA-1 recomputed so that every check of the format passes.
void forge_first_value(const std::filesystem::path& path, int band, double value) {
  std::ifstream in(path, std::ios::binary);
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  in.close();
  const std::size_t first_value = bytes.size() - 20 - 16 * band_size(band);
  std::memcpy(bytes.data() + first_value, &value, sizeof value);
  const Sha1Digest digest = sha1(std::as_bytes(std::span<const char>(bytes.data(), bytes.size() - 20)));
  std::memcpy(bytes.data() + bytes.size() - 20, digest.data(), digest.size());
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

// Hostile cache directories (issue 21): a FIFO under a band file's name must not block (open
// without O_NONBLOCK waited for a writer forever), and a forged file of NaNs with a valid
// checksum must not be served: both are reported as damaged, removed and recomputed.
TEST(CoefficientCache, FifosAndForgedNaNsAreRefused) {
  TempDir dir;
  const ModelSource s = source_of(small_mesh());
  CacheOptions options;
  options.disk_directory = dir.path();
  {
    CoefficientCache cache(options);
    ASSERT_TRUE(cache.bands(s, 0, 2));
  }
  ASSERT_EQ(::unlink(band_file(dir.path(), s, 1).c_str()), 0);
  ASSERT_EQ(::mkfifo(band_file(dir.path(), s, 1).c_str(), 0600), 0);
  {
    // Band 2 rewritten with NaN values and a recomputed SHA-1: a forger's file, or a bug's.
    forge_first_value(band_file(dir.path(), s, 2), 2, std::numeric_limits<double>::quiet_NaN());
  }
  Diagnostics log;
  options.diagnostics = log.sink();
  std::vector<std::string>& messages = log.lines;
  CoefficientCache cache(options);
  std::vector<BandOrigin> origins;
  auto r = cache.bands(s, 0, 2, [&](int, BandOrigin o) { origins.push_back(o); });
  ASSERT_TRUE(r);
  EXPECT_EQ(origins, (std::vector<BandOrigin>{BandOrigin::kDisk, BandOrigin::kComputed, BandOrigin::kComputed}));
  for (const auto& c : (*r)[2]->values) EXPECT_TRUE(std::isfinite(c.real()) && std::isfinite(c.imag()));
  EXPECT_EQ(cache.stats().corrupt_files, 2u);
  ASSERT_EQ(messages.size(), 2u);
  EXPECT_NE(messages[0].find("not a regular file"), std::string::npos) << messages[0];
  EXPECT_NE(messages[1].find("not finite"), std::string::npos) << messages[1];
  EXPECT_TRUE(std::filesystem::is_regular_file(band_file(dir.path(), s, 1))) << "rewritten as a band file";
}

// A forged file of finite values with a recomputed checksum (issue 21): values above the bound
// |c_k| <= c_0 = V/L³ of a whole model are damage — reported, deleted, recomputed.
TEST(CoefficientCache, ForgedValuesAboveTheSolidsBoundAreRefused) {
  TempDir dir;
  const ModelSource s = source_of(small_mesh());
  CacheOptions options;
  options.disk_directory = dir.path();
  double c0 = 0;
  {
    CoefficientCache cache(options);
    auto r = cache.bands(s, 0, 2);
    ASSERT_TRUE(r);
    c0 = std::abs((*r)[0]->values[0]);
  }
  ASSERT_LT(c0, 0.5);
  {
    // Finite, below 1, above this solid's c_0.
    forge_first_value(band_file(dir.path(), s, 2), 2, 0.75);
  }
  Diagnostics log;
  options.diagnostics = log.sink();
  CoefficientCache cache(options);
  std::vector<BandOrigin> origins;
  auto r = cache.bands(s, 0, 2, [&](int, BandOrigin o) { origins.push_back(o); });
  ASSERT_TRUE(r);
  EXPECT_EQ(origins, (std::vector<BandOrigin>{BandOrigin::kDisk, BandOrigin::kDisk, BandOrigin::kComputed}));
  for (const auto& c : (*r)[2]->values) EXPECT_LE(std::abs(c), c0);
  EXPECT_EQ(cache.stats().corrupt_files, 1u);
  ASSERT_EQ(log.lines.size(), 1u);
  EXPECT_NE(log.lines[0].find("above the bound V/L^3"), std::string::npos) << log.lines[0];
}

// With a band key (issue 21): entries carry an HMAC; a forged entry of plausible values with a
// recomputed SHA-1 — which the bound above lets through — is refused, and so are entries without
// a MAC (an unkeyed cache's) and entries under another key. Each is reported, deleted, recomputed.
TEST(CoefficientCache, WithABandKeyOnlyEntriesWithItsMacAreServed) {
  TempDir dir;
  const ModelSource s = source_of(small_mesh());
  CacheOptions plain;
  plain.disk_directory = dir.path();
  CacheOptions keyed = plain;
  keyed.band_key = std::make_shared<const SecretKey>(std::vector<std::uint8_t>(32, 0x11));
  CacheOptions other_key = plain;
  other_key.band_key = std::make_shared<const SecretKey>(std::vector<std::uint8_t>(32, 0x22));
  std::vector<BandPtr> good;
  {
    CoefficientCache cache(plain);  // bands 0..2 without a MAC
    ASSERT_TRUE(cache.bands(s, 0, 2));
  }
  {
    CoefficientCache cache(other_key);  // band 3 under another key
    ASSERT_TRUE(cache.bands(s, 3, 3));
  }
  {
    CoefficientCache cache(keyed);  // band 4 under this key: forged below
    auto r = cache.bands(s, 4, 5);
    ASSERT_TRUE(r);
  }
  {
    CoefficientCache reference(CacheOptions{});
    auto r = reference.bands(s, 0, 5);
    ASSERT_TRUE(r);
    good = *r;
  }
  // Plausible values (half the true ones, within the bound of the solid), SHA-1 recomputed.
  {
    const auto path = band_file(dir.path(), s, 4);
    std::ifstream in(path, std::ios::binary);
    std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    in.close();
    ASSERT_EQ(bytes.size(), 60 + model_key(s).text().size() + 16 + 16 * band_size(4) + 32 + 20);
    const std::size_t first_value = bytes.size() - 20 - 32 - 16 * band_size(4);
    const double half = 0.5 * good[4]->values[0].real();
    std::memcpy(bytes.data() + first_value, &half, sizeof half);
    const Sha1Digest digest = sha1(std::as_bytes(std::span<const char>(bytes.data(), bytes.size() - 20)));
    std::memcpy(bytes.data() + bytes.size() - 20, digest.data(), digest.size());
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  }
  {
    // Without the key the forgery passes every check (what the key is for).
    CoefficientCache unkeyed(plain);
    BandPtr forged = unkeyed.find(model_key(s), 4);
    ASSERT_NE(forged, nullptr);
    EXPECT_NE(forged->values, good[4]->values);
    EXPECT_EQ(unkeyed.stats().corrupt_files, 0u);
  }
  Diagnostics log;
  keyed.diagnostics = log.sink();
  CoefficientCache cache(keyed);
  std::vector<BandOrigin> origins;
  auto r = cache.bands(s, 0, 5, [&](int, BandOrigin o) { origins.push_back(o); });
  ASSERT_TRUE(r);
  for (int b = 0; b <= 5; ++b) EXPECT_EQ((*r)[b]->values, good[b]->values) << "band " << b << ": never a forged value";
  EXPECT_EQ(origins, (std::vector<BandOrigin>{BandOrigin::kComputed, BandOrigin::kComputed, BandOrigin::kComputed,
                                              BandOrigin::kComputed, BandOrigin::kComputed, BandOrigin::kDisk}));
  EXPECT_EQ(cache.stats().corrupt_files, 5u);
  ASSERT_EQ(log.lines.size(), 5u);
  for (int b = 0; b <= 2; ++b) {
    EXPECT_NE(log.lines[b].find(band_file(dir.path(), s, b).string() +
                                ": damaged file (no MAC: a version 2 file, written without a band key"),
              std::string::npos)
        << log.lines[b];
  }
  for (int b = 3; b <= 4; ++b) {
    EXPECT_NE(log.lines[b].find(band_file(dir.path(), s, b).string() + ": damaged file (MAC mismatch"),
              std::string::npos)
        << log.lines[b];
    EXPECT_NE(log.lines[b].find("deleted, recomputing"), std::string::npos) << log.lines[b];
  }
  // Rewritten with this key's MAC: a second keyed cache reads all six from disk.
  log.lines.clear();
  CoefficientCache again(keyed);
  origins.clear();
  ASSERT_TRUE(again.bands(s, 0, 5, [&](int, BandOrigin o) { origins.push_back(o); }));
  EXPECT_EQ(origins, std::vector<BandOrigin>(6, BandOrigin::kDisk));
  EXPECT_TRUE(log.lines.empty());
}

TEST(CoefficientCache, DiskBudgetEvictsOldestFilesFirst) {
  const ModelSource s = source_of(small_mesh());
  std::vector<std::uintmax_t> file_size(6);
  {
    TempDir probe;
    CacheOptions options;
    options.disk_directory = probe.path();
    CoefficientCache cache(options);
    ASSERT_TRUE(cache.bands(s, 0, 5));
    for (int b = 0; b <= 5; ++b) file_size[b] = std::filesystem::file_size(band_file(probe.path(), s, b));
  }
  TempDir dir;
  CacheOptions options;
  options.disk_directory = dir.path();
  options.disk_budget_bytes = file_size[3] + file_size[4] + file_size[5];
  {
    CoefficientCache cache(options);
    ASSERT_TRUE(cache.bands(s, 0, 5));
    const CacheStats st = cache.stats();
    EXPECT_EQ(st.disk_evictions, 3u);
    EXPECT_EQ(st.disk_files, 3u);
    EXPECT_EQ(st.disk_bytes, options.disk_budget_bytes);
  }
  for (int b = 0; b <= 5; ++b) EXPECT_EQ(std::filesystem::exists(band_file(dir.path(), s, b)), b >= 3) << b;
  // Reopened with a smaller budget, the directory is trimmed at once, oldest mtime first: make
  // band 5 the oldest, so 3 and 4 stay.
  const auto now = std::filesystem::file_time_type::clock::now();
  std::filesystem::last_write_time(band_file(dir.path(), s, 5), now - std::chrono::hours(2));
  std::filesystem::last_write_time(band_file(dir.path(), s, 3), now - std::chrono::hours(1));
  options.disk_budget_bytes = file_size[4] + file_size[5];
  ASSERT_LT(file_size[3], file_size[4]);
  ASSERT_LT(file_size[4], file_size[5]);
  CoefficientCache reopened(options);
  EXPECT_EQ(reopened.stats().disk_bytes, file_size[3] + file_size[4]);
  EXPECT_FALSE(std::filesystem::exists(band_file(dir.path(), s, 5)));
  EXPECT_TRUE(std::filesystem::exists(band_file(dir.path(), s, 3)));
  // A disk hit refreshes the file's place: after reading 3, band 4 is the oldest.
  BandOrigin origin{};
  ASSERT_TRUE(reopened.band(s, 3, &origin));
  EXPECT_EQ(origin, BandOrigin::kDisk);
  ASSERT_TRUE(reopened.band(s, 5, &origin));  // recomputed and written: evicts 4
  EXPECT_EQ(origin, BandOrigin::kComputed);
  EXPECT_FALSE(std::filesystem::exists(band_file(dir.path(), s, 4)));
  EXPECT_TRUE(std::filesystem::exists(band_file(dir.path(), s, 3)));
  EXPECT_TRUE(std::filesystem::exists(band_file(dir.path(), s, 5)));
}

TEST(CoefficientCache, ConcurrentRequestsForOneBandComputeItOnce) {
  const ModelSource s = source_of(small_mesh());
  std::atomic<int> computations{0};
  CacheOptions options;
  options.on_compute = [&](const ModelKey&, int) {
    ++computations;
    // Hold the computation open so every thread arrives while it is in flight.
    std::this_thread::sleep_for(std::chrono::milliseconds(150));
  };
  CoefficientCache cache(options);
  constexpr int kThreads = 4;
  std::latch start(kThreads);
  std::vector<BandPtr> results(kThreads);
  std::vector<std::thread> threads;
  for (int i = 0; i < kThreads; ++i) {
    threads.emplace_back([&, i] {
      start.arrive_and_wait();
      auto r = cache.band(s, 4);
      if (r) results[i] = *r;
    });
  }
  for (auto& t : threads) t.join();
  EXPECT_EQ(computations.load(), 1);
  for (const BandPtr& r : results) {
    ASSERT_NE(r, nullptr);
    EXPECT_EQ(r, results[0]);
  }
  const CacheStats st = cache.stats();
  EXPECT_EQ(st.computed_bands, 1u);
  EXPECT_EQ(st.shared_waits + st.memory_hits, 3u);
}

TEST(CoefficientCache, ConcurrentRangesShareTheWork) {
  TempDir dir;
  const ModelSource s = source_of(small_mesh());
  CacheOptions options;
  options.disk_directory = dir.path();
  options.memory_budget_bytes = 6'000;  // forces evictions while threads read
  CoefficientCache cache(options);
  constexpr int kThreads = 4;
  std::latch start(kThreads);
  std::atomic<int> failures{0};
  std::vector<std::thread> threads;
  for (int i = 0; i < kThreads; ++i) {
    threads.emplace_back([&, i] {
      start.arrive_and_wait();
      for (int round = 0; round < 3; ++round) {
        auto r = (i % 2 == 0) ? cache.bands(s, 0, 6) : cache.bands(s, 3, 6);
        if (!r) ++failures;
        for (int b = 6; b >= 0; --b) {
          if (!cache.band(s, b)) ++failures;
        }
      }
    });
  }
  for (auto& t : threads) t.join();
  EXPECT_EQ(failures.load(), 0);
  const CacheStats st = cache.stats();
  EXPECT_EQ(st.computed_bands, 7u) << "each band computed once; later misses come from disk";
  EXPECT_EQ(st.corrupt_files, 0u);
  EXPECT_GT(st.memory_evictions, 0u);
  EXPECT_GT(st.disk_hits, 0u);
}

// Max |c − c_exact| over bands `check` of a whole model, relative to V/L³ (= Re c_0 exact).
double max_error_vs_exact(const ModelSource& s, const std::vector<BandPtr>& got, std::initializer_list<int> check) {
  int top = 0;
  for (int b : check) top = std::max(top, b);
  const ExactFrameEngine exact(*s.mesh, s.frame, top);
  const double volume_fraction = exact.coefficients(band_wavenumbers(0))[0].real();
  double worst = 0;
  for (int b : check) {
    const auto ks = band_wavenumbers(b);
    const auto want = exact.coefficients(ks);
    const BandPtr& band = got[static_cast<std::size_t>(b)];
    EXPECT_EQ(band->values.size(), want.size());
    for (std::size_t i = 0; i < want.size() && i < band->values.size(); ++i) {
      worst = std::max(worst, std::abs(band->values[i] - want[i]) / volume_fraction);
    }
  }
  return worst;
}

// Filling many bands of a whole model goes through the planner's spectrum fills (band_planner.hpp)
// where they pay, within the tolerance of the exact engine, every band still reported in order.
TEST(CoefficientCache, ManyBandsOfAWholeModelComeFromFullSpectrumFills) {
  // Bands 0..32 of spot-6k: ~1 s band by band on the exact engine, ~0.3 s as one fill.
  const int top = 32;
  const ModelSource s = source_of(std::make_shared<const TriangleMesh>(test::reference_mesh("spot-6k.ply")));
  CacheOptions options;
  int computed = 0;
  options.on_compute = [&](const ModelKey&, int) { ++computed; };
  CoefficientCache cache(options);
  auto plan = cache.plan(s, 0, top);
  ASSERT_TRUE(plan) << plan.error().message;
  std::size_t fills = 0;
  for (const PlanStep& step : plan->steps) fills += step.engine == PlanEngine::kSpectrum;
  ASSERT_GE(fills, 1u) << plan->describe();
  std::vector<int> order;
  auto r = cache.bands(s, 0, top, [&](int b, BandOrigin origin) {
    order.push_back(b);
    // A fill's other bands are stored by it: memory hits after its first band.
    const PlanStep* step = plan->step_for(b);
    ASSERT_NE(step, nullptr);
    EXPECT_EQ(origin, step->engine == PlanEngine::kSpectrum && b != step->first ? BandOrigin::kMemory
                                                                                   : BandOrigin::kComputed)
        << b;
  });
  ASSERT_TRUE(r) << r.error().message;
  const CacheStats st = cache.stats();
  EXPECT_EQ(st.spectrum_fills, fills);
  EXPECT_EQ(static_cast<std::uint64_t>(computed), st.computed_bands);
  ASSERT_EQ(order.size(), static_cast<std::size_t>(top + 1));
  for (int b = 0; b <= top; ++b) EXPECT_EQ(order[static_cast<std::size_t>(b)], b);
  const double err = max_error_vs_exact(s, *r, {0, 1, 2, 3, top / 2, top});
  EXPECT_LE(err, options.planner.spectrum_tolerance);
  std::printf("[ spot-6k ] bands 0..%d planned %s: max |c - c_exact| = %.2e V/L^3\n", top, plan->describe().c_str(),
              err);
  // Off by option: the same range is exact (and agrees with the spectrum's values).
  CacheOptions exact_only;
  exact_only.planner.spectrum_tolerance = 0;
  CoefficientCache plain(exact_only);
  auto e = plain.bands(s, top - 1, top);
  ASSERT_TRUE(e);
  EXPECT_EQ(plain.stats().spectrum_fills, 0u);
  for (std::size_t i = 0; i < (*e)[1]->values.size(); ++i) {
    EXPECT_NEAR(std::abs((*e)[1]->values[i] - (*r)[static_cast<std::size_t>(top)]->values[i]), 0.0,
                options.planner.spectrum_tolerance * (*r)[0]->values[0].real());
  }
}

// A looser fill tolerance: its own key, its own (cheaper) fills within it, never served for the
// default key; the default key's bands serve it.
TEST(CoefficientCache, LooseFillTolerancesAreKeptApart) {
  const int top = 32;
  const ModelSource s = source_of(std::make_shared<const TriangleMesh>(test::reference_mesh("spot-6k.ply")));
  ModelSource loose = s;
  loose.fill_tolerance = 1e-8;
  EXPECT_EQ(model_key(s).text().find("fill-tolerance"), std::string::npos);
  EXPECT_NE(model_key(loose).text().find("fill-tolerance=1e-08"), std::string::npos);
  EXPECT_EQ(model_key(loose).default_tolerance(), model_key(s));
  CacheOptions options;
  std::vector<std::string> computed;
  options.on_compute = [&](const ModelKey& key, int) { computed.push_back(key.text()); };
  CoefficientCache cache(options);
  auto r = cache.bands(loose, 0, top);
  ASSERT_TRUE(r) << r.error().message;
  ASSERT_GE(cache.stats().spectrum_fills, 1u);
  const double err = max_error_vs_exact(s, *r, {1, 2, top / 2, top});
  EXPECT_LE(err, loose.fill_tolerance);
  std::printf("[ spot-6k ] bands 0..%d at fill tolerance 1e-8: max |c - c_exact| = %.2e V/L^3\n", top, err);
  // The default key computes its own band: the loose values are not served for it.
  const std::size_t before = computed.size();
  BandOrigin origin{};
  auto exact = cache.band(s, top, &origin);
  ASSERT_TRUE(exact);
  EXPECT_EQ(origin, BandOrigin::kComputed);
  ASSERT_EQ(computed.size(), before + 1);
  EXPECT_EQ(computed.back(), model_key(s).text());
  // A loose request is served by the default key's band (tighter is fine).
  CoefficientCache second(options);
  auto tight = second.band(s, 5);
  ASSERT_TRUE(tight);
  auto served = second.band(loose, 5, &origin);
  ASSERT_TRUE(served);
  EXPECT_EQ(origin, BandOrigin::kMemory);
  EXPECT_EQ(served->get(), tight->get());
}

// Few bands or a small model stay on the exact engine, bit for bit.
TEST(CoefficientCache, FewBandsStayExact) {
  const ModelSource s = source_of(small_mesh());
  CoefficientCache cache(CacheOptions{});
  auto r = cache.bands(s, 0, 6);
  ASSERT_TRUE(r);
  EXPECT_EQ(cache.stats().spectrum_fills, 0u);
  const ExactFrameEngine exact(*s.mesh, s.frame, 6);
  EXPECT_EQ((*r)[6]->values, exact.coefficients(band_wavenumbers(6)));
}

// A stream asks band after band with the steps of its plan: a fill's step stores every band <= K
// (in memory and on disk), so the following bands are memory hits; values within the tolerance.
TEST(CoefficientCache, PlannedBandByBandStreamStoresAFillsBands) {
  TempDir dir;
  const ModelSource s = source_of(std::make_shared<const TriangleMesh>(test::reference_mesh("spot-6k.ply")));
  CacheOptions options;
  options.disk_directory = dir.path();
  // Latency is not weighed here: the first band that a fill pays for starts one.
  options.planner.fill_latency = 1e9;
  CoefficientCache cache(options);
  auto plan = cache.plan(s, 0, 32);
  ASSERT_TRUE(plan) << plan.error().message;
  const PlanStep* fill = nullptr;
  for (const PlanStep& step : plan->steps) {
    if (step.engine == PlanEngine::kSpectrum) fill = &step;
  }
  ASSERT_NE(fill, nullptr) << plan->describe();
  std::vector<BandPtr> got;
  std::vector<BandOrigin> origins;
  for (int b = 0; b <= 32; ++b) {
    BandOrigin origin = BandOrigin::kComputed;
    auto r = cache.band(s, b, &origin, plan->step_for(b));
    ASSERT_TRUE(r) << r.error().message;
    got.push_back(*r);
    origins.push_back(origin);
  }
  const CacheStats st = cache.stats();
  EXPECT_GE(st.spectrum_fills, 1u);
  EXPECT_GT(st.prefetched_bands, 0u);
  EXPECT_EQ(origins.back(), BandOrigin::kMemory);
  EXPECT_TRUE(std::filesystem::exists(band_file(dir.path(), s, fill->K)));
  EXPECT_EQ(st.computed_bands + st.memory_hits, 33u);
  EXPECT_LE(max_error_vs_exact(s, got, {0, 5, 17, 20, 32}), options.planner.spectrum_tolerance);
  // A band asked alone (no plan) is planned alone: band 20 by itself does not pay for a fill.
  CoefficientCache fresh(CacheOptions{});
  ASSERT_TRUE(fresh.band(s, 20));
  EXPECT_EQ(fresh.stats().spectrum_fills, 0u);
}

TEST(CoefficientCache, UnusableDirectoryDisablesTheDiskTier) {
  TempDir dir;
  const std::filesystem::path file = dir.path() / "not-a-directory";
  std::ofstream(file) << "x";
  std::vector<std::string> messages;
  CacheOptions options;
  options.disk_directory = file;
  options.diagnostics = [&](std::string_view line) { messages.emplace_back(line); };
  CoefficientCache cache(options);
  EXPECT_FALSE(cache.stats().disk_enabled);
  ASSERT_EQ(messages.size(), 1u);
  EXPECT_TRUE(cache.band(source_of(small_mesh()), 1));
}

}  // namespace
}  // namespace chihat
