// chihat-fill: the whole-model bands 0..B of one mesh computed on P MPI ranks and written where a
// server reads them (its --cache-dir) or into one band file (-o). docs/scaling.md has the model
// of time, memory and traffic; README.md how to run it.
//
//   mpirun -np P chihat-fill MESH --to B --cache-dir DIR
//
// Every rank reads and validates the mesh (so every rank knows the whole model's frame, key and
// volume), computes the partial spectrum of its share of the triangles (fill_plan.hpp), and one
// MPI_Reduce_scatter sums the partial bands so that each rank ends up owning whole bands, which
// it writes itself. Collective status checks between the stages make every rank stop, with
// the failing rank and its cause named, before anything is written.
#include <mpi.h>
#include <sys/resource.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <chrono>
#include <climits>
#include <cstdarg>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <CLI/CLI.hpp>

#include "chihat/bands/band_file.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/base/atomic_file.hpp"
#include "chihat/base/hmac.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/store/coefficient_cache.hpp"
#include "chihat/store/whole_model.hpp"
#include "fill/fill_plan.hpp"
#ifdef CHIHAT_HAVE_REDIS
#include "store/redis_store.hpp"
#endif

namespace {

using namespace chihat;
using namespace chihat::fill;
using Clock = std::chrono::steady_clock;

constexpr int kExitUsage = 2;
constexpr int kExitFailed = 1;

struct Flags {
  std::string mesh, cache_dir, output, redis_url;
  std::string band_key_file;  // --band-key-file: the server's, so that it accepts what is written
  int to = -1;
  int threads = 0;
  double tolerance = FillOptions{}.tolerance;
  int spectrum_max_band = FillOptions{}.spectrum_max_band;
  bool measure_fft = false;
  std::string engine = "auto";
};

class Rank {
 public:
  Rank() {
    MPI_Comm_rank(MPI_COMM_WORLD, &rank_);
    MPI_Comm_size(MPI_COMM_WORLD, &size_);
    // Ranks on this machine: they share its cores.
    MPI_Comm local;
    MPI_Comm_split_type(MPI_COMM_WORLD, MPI_COMM_TYPE_SHARED, rank_, MPI_INFO_NULL, &local);
    MPI_Comm_size(local, &local_size_);
    MPI_Comm_free(&local);
  }
  int rank() const { return rank_; }
  int size() const { return size_; }
  int local_size() const { return local_size_; }

  // One line on stderr, prefixed with the rank and the seconds since start.
  __attribute__((format(printf, 2, 3))) void say(const char* format, ...) const {
    char text[1024];
    va_list args;
    va_start(args, format);
    std::vsnprintf(text, sizeof text, format, args);
    va_end(args);
    std::fprintf(stderr, "chihat-fill: rank %d/%d [%7.2f s] %s\n", rank_, size_, seconds(), text);
    std::fflush(stderr);
  }
  double seconds() const { return std::chrono::duration<double>(Clock::now() - start_).count(); }

  // Collective: every rank passes its own status; false on every rank when any failed. A failing
  // rank names its cause itself; rank 0 then says which ranks failed at which stage.
  bool all_ok(const std::string& stage, const std::string& my_error) const {
    const int mine = my_error.empty() ? 0 : 1;
    std::vector<int> status(static_cast<std::size_t>(size_));
    MPI_Allgather(&mine, 1, MPI_INT, status.data(), 1, MPI_INT, MPI_COMM_WORLD);
    if (mine) say("error: %s: %s", stage.c_str(), my_error.c_str());
    std::string failed;
    for (int r = 0; r < size_; ++r) {
      if (status[static_cast<std::size_t>(r)]) failed += (failed.empty() ? "" : ", ") + std::to_string(r);
    }
    if (failed.empty()) return true;
    if (rank_ == 0) {
      std::fprintf(stderr, "chihat-fill: failed at stage '%s' on rank(s) %s; nothing more is written\n", stage.c_str(),
                   failed.c_str());
    }
    return false;
  }

 private:
  int rank_ = 0, size_ = 1, local_size_ = 1;
  Clock::time_point start_ = Clock::now();
};

// A directory the bands can be written to: created if missing, then probed with an atomic write
// (a read-only or full file system fails here, not after the computation). "" when usable.
std::string check_cache_dir(const std::filesystem::path& dir, int rank) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec || !std::filesystem::is_directory(dir, ec)) {
    return dir.string() + ": cannot create the cache directory (" + (ec ? ec.message() : "not a directory") + ")";
  }
  const std::filesystem::path probe = dir / (".chihat-fill-probe-" + std::to_string(rank));
  auto written = write_file_atomically(probe, "probe");
  if (!written) return dir.string() + ": cache directory not writable (" + written.error().message + ")";
  std::filesystem::remove(probe, ec);
  return {};
}

// MPI counts are int: the reduction moves 2 doubles per coefficient.
bool fits_mpi_count(std::size_t coefficients) { return coefficients <= static_cast<std::size_t>(INT_MAX / 2); }

int run(const Flags& flags, const Rank& me) {
  const int P = me.size(), r = me.rank();
  const int threads = flags.threads > 0
                          ? flags.threads
                          : std::max(1, static_cast<int>(std::thread::hardware_concurrency()) / me.local_size());
  // The engines' parallel loops run in oneTBB's arena: bounded here so P ranks on one machine
  // do not oversubscribe its cores.
  tbb::global_control limit(tbb::global_control::max_allowed_parallelism, static_cast<std::size_t>(threads));
  const int B = flags.to;

  // Stage 1: read and validate the whole model; its frame, key and volume, same on every rank.
  std::string error;
  std::optional<ModelSource> source;
  double volume = 0;
  std::size_t T = 0;
  {
    auto solid = load_solid(flags.mesh);
    if (!solid) {
      error = solid.error().message;
    } else {
      volume = solid->report.volume;
      T = solid->report.triangles;
      for (const std::string& w : solid->report.warnings) {
        if (r == 0) me.say("warning: %s", w.c_str());
      }
      auto made = whole_model_source(std::move(*solid));
      if (!made) {
        error = flags.mesh + ": " + made.error().message;
      } else {
        source.emplace(std::move(*made));
      }
    }
  }
  if (error.empty() && !fits_mpi_count(cumulative_size(B))) {
    error = "bands 0.." + std::to_string(B) + " hold " + std::to_string(cumulative_size(B)) +
            " coefficients, more than one MPI reduction moves (" + std::to_string(INT_MAX / 2) + ")";
  }
  if (error.empty() && !flags.cache_dir.empty()) error = check_cache_dir(flags.cache_dir, r);
  std::shared_ptr<const SecretKey> band_key;
  if (error.empty() && !flags.band_key_file.empty()) {
    auto key = read_secret_key_file(flags.band_key_file, "--band-key-file");
    if (key) {
      band_key = std::make_shared<const SecretKey>(std::move(*key));
    } else {
      error = key.error().message;
    }
  }
#ifdef CHIHAT_HAVE_REDIS
  // The replicas' shared band store (--redis): reachable from every rank before any work.
  std::shared_ptr<server::RedisStore> redis;
  if (error.empty() && !flags.redis_url.empty()) {
    auto endpoint = server::parse_redis_url(flags.redis_url);
    if (!endpoint) {
      error = endpoint.error().message;
    } else {
      redis = std::make_shared<server::RedisStore>(*endpoint, server::RedisStoreOptions{});
      if (auto pong = redis->ping(); !pong.empty()) error = pong;
    }
  }
#endif
  if (!me.all_ok("inputs", error)) return kExitFailed;
  const ModelKey key = model_key(*source);
  if (r == 0) {
    me.say("loaded %s: %zu triangles, volume %.6g, frame period %.6g; key %s", flags.mesh.c_str(), T, volume,
           source->frame.period(), key.digest().c_str());
  }

  // Stage 2: the split. Triangles by count; bands after the reduction by coefficient count.
  const TriangleRange range = triangle_range(T, P, r);
  const std::vector<int> owners = band_owners(B, P);
  const int own_from = owners[static_cast<std::size_t>(r)], own_to = owners[static_cast<std::size_t>(r) + 1] - 1;
  const TriangleMesh part = part_mesh(*source->mesh, range);
  me.say("triangles [%zu, %zu) (%zu of %zu); owns bands %d..%d (%zu of %zu coefficients); %d thread(s)", range.begin,
         range.end, range.size(), T, own_from, own_to,
         own_to >= own_from ? cumulative_size(own_to) - cumulative_size(own_from - 1) : std::size_t{0},
         cumulative_size(B), threads);

  // The engine: rank 0 decides from its share (the shares are equal in size) and tells the others,
  // so every rank computes every mode the same way (the parts' sum needs it: fill_plan.hpp).
  FillOptions options;
  options.tolerance = flags.tolerance;
  options.spectrum_max_band = flags.spectrum_max_band;
  options.threads = threads;
  options.measure_fft = flags.measure_fft;
  int engine_code = 0;
  if (r == 0) {
    // Calibrated on this machine as the server calibrates its planner at start (0.1–0.3 s).
    const CostModel cost = CostModel::calibrate(SpectrumEngine(spectrum_options(options, 0)), threads);
    me.say("cost model calibrated in %.2f s: exact %.2f ns per triangle·coefficient, spectrum × %.2f",
           cost.calibration_seconds, cost.frame_ns_per_pair, cost.spectrum_scale);
    double exact_s = 0, spectrum_s = 0;
    FillEngine engine = choose_engine(part, source->frame, B, options, cost, &exact_s, &spectrum_s);
    if (flags.engine != "auto") engine = flags.engine == "spectrum" ? FillEngine::kSpectrum : FillEngine::kExact;
    engine_code = engine == FillEngine::kSpectrum ? 1 : 0;
    me.say("engine: %s (%s; estimated per rank: exact %.3g s, spectrum %.3g s)", to_string(engine),
           flags.engine == "auto" ? "cost model" : "--engine", exact_s, spectrum_s);
  }
  MPI_Bcast(&engine_code, 1, MPI_INT, 0, MPI_COMM_WORLD);
  const FillEngine engine = engine_code == 1 ? FillEngine::kSpectrum : FillEngine::kExact;

  // Stage 3: this rank's partial bands 0..B.
  const double t_compute = me.seconds();
  std::vector<std::complex<double>> partial;
  SpectrumStats spectrum_stats;
  try {
    auto computed = partial_bands(part, source->frame, B, engine, volume, P, options, &spectrum_stats);
    if (!computed) {
      error = computed.error().message;
    } else {
      partial = std::move(*computed);
    }
  } catch (const std::bad_alloc&) {
    error = "out of memory computing bands 0.." + std::to_string(B) + " of " + std::to_string(range.size()) +
            " triangles";
  }
  if (error.empty()) {
    me.say("computed the partial bands 0..%d (%s) in %.2f s", B, to_string(engine), me.seconds() - t_compute);
    if (engine == FillEngine::kSpectrum) {
      me.say("spectrum K = %d: grid n = %d (%.0f MB), %zu points, w = %d; setup %.2f s, plan %.2f s, spread %.2f s, "
             "FFT %.2f s, low band %.2f s, assembly %.2f s",
             spectrum_stats.K, spectrum_stats.fine_grid, static_cast<double>(spectrum_stats.grid_bytes) / 1e6,
             spectrum_stats.points, spectrum_stats.width, spectrum_stats.seconds_setup, spectrum_stats.seconds_plan,
             spectrum_stats.seconds_spread, spectrum_stats.seconds_fft, spectrum_stats.seconds_low,
             spectrum_stats.seconds_assemble);
    }
  }
  if (!me.all_ok("compute", error)) return kExitFailed;

  // Stage 4: one reduction; rank q receives the sums of its bands owners[q]..owners[q+1]−1.
  const double t_reduce = me.seconds();
  std::vector<int> counts(static_cast<std::size_t>(P));
  for (int q = 0; q < P; ++q) {
    counts[static_cast<std::size_t>(q)] =
        2 * static_cast<int>(cumulative_size(owners[static_cast<std::size_t>(q) + 1] - 1) -
                             cumulative_size(owners[static_cast<std::size_t>(q)] - 1));
  }
  std::vector<std::complex<double>> mine(static_cast<std::size_t>(counts[static_cast<std::size_t>(r)] / 2));
  // complex<double> is two doubles (real, imaginary) by the standard's layout rule, and sums
  // componentwise: MPI_DOUBLE with MPI_SUM adds them exactly as complex addition does.
  MPI_Reduce_scatter(partial.data(), mine.data(), counts.data(), MPI_DOUBLE, MPI_SUM, MPI_COMM_WORLD);
  partial = {};
  me.say("reduced: %zu coefficients received (%.1f MB) in %.2f s", mine.size(), 16e-6 * static_cast<double>(mine.size()),
         me.seconds() - t_reduce);

  // Stage 5: each owner writes its bands (atomic files, cache_entry_file.cpp's format through
  // CoefficientCache::put); -o: rank 0 gathers every band into one model file.
  const double t_write = me.seconds();
  if ((!flags.cache_dir.empty() || !flags.redis_url.empty()) && own_to >= own_from) {
    CacheOptions cache_options;
    cache_options.disk_directory = flags.cache_dir;
    cache_options.band_key = band_key;
#ifdef CHIHAT_HAVE_REDIS
    cache_options.shared_store = redis;
    const std::uint64_t redis_errors = redis ? redis->status().errors : 0;
#endif
    cache_options.memory_budget_bytes = 0;  // write-through only: nothing is kept in memory
    // Never evict: the directory may hold other models' bands, and budgets are the server's.
    cache_options.disk_budget_bytes = UINT64_MAX;
    std::string diagnostics;
    cache_options.diagnostics = [&](std::string_view line) { diagnostics += std::string(line) + "; "; };
    CoefficientCache cache(std::move(cache_options));
    std::size_t offset = 0;
    for (int b = own_from; b <= own_to && error.empty(); ++b) {
      auto values = std::make_shared<BandValues>();
      values->band = b;
      values->values.assign(mine.begin() + static_cast<std::ptrdiff_t>(offset),
                            mine.begin() + static_cast<std::ptrdiff_t>(offset + band_size(b)));
      offset += band_size(b);
      if (auto put = cache.put(key, std::move(values)); !put) error = put.error().message;
    }
    const CacheStats stats = cache.stats();
    const auto count = static_cast<std::uint64_t>(own_to - own_from + 1);
    if (error.empty() && !flags.cache_dir.empty() &&
        (!stats.disk_enabled || stats.disk_write_failures > 0 || stats.disk_writes != count)) {
      error = "writing bands " + std::to_string(own_from) + ".." + std::to_string(own_to) + " to " + flags.cache_dir +
              " failed (" + std::to_string(stats.disk_writes) + " written): " + diagnostics;
    }
#ifdef CHIHAT_HAVE_REDIS
    if (error.empty() && redis && (stats.shared_writes != count || redis->status().errors != redis_errors)) {
      error = "writing bands " + std::to_string(own_from) + ".." + std::to_string(own_to) + " to " +
              redis->endpoint().describe() + " failed (" + std::to_string(redis->status().errors - redis_errors) +
              " failed command(s))";
    }
#endif
    if (error.empty()) {
      const std::string where = flags.cache_dir.empty() ? flags.redis_url
                                : flags.redis_url.empty() ? flags.cache_dir
                                                          : flags.cache_dir + " and " + flags.redis_url;
      me.say("wrote bands %d..%d to %s in %.2f s", own_from, own_to, where.c_str(), me.seconds() - t_write);
    }
  }
  if (!flags.output.empty()) {
    std::vector<int> displs(static_cast<std::size_t>(P), 0);
    for (int q = 1; q < P; ++q) {
      displs[static_cast<std::size_t>(q)] =
          displs[static_cast<std::size_t>(q) - 1] + counts[static_cast<std::size_t>(q) - 1];
    }
    std::vector<std::complex<double>> all(r == 0 ? cumulative_size(B) : 0);
    MPI_Gatherv(mine.data(), counts[static_cast<std::size_t>(r)], MPI_DOUBLE, all.data(), counts.data(), displs.data(),
                MPI_DOUBLE, 0, MPI_COMM_WORLD);
    if (r == 0) {
      ModelBands bands{source->frame, {}};
      std::size_t offset = 0;
      for (int b = 0; b <= B; ++b) {
        bands.bands.emplace_back(all.begin() + static_cast<std::ptrdiff_t>(offset),
                                 all.begin() + static_cast<std::ptrdiff_t>(offset + band_size(b)));
        offset += band_size(b);
      }
      if (auto saved = save_bands(bands, flags.output); !saved) {
        error = saved.error().message;
      } else {
        me.say("wrote bands 0..%d to %s", B, flags.output.c_str());
      }
    }
  }
  if (!me.all_ok("write", error)) return kExitFailed;
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  me.say("peak memory %.0f MB", static_cast<double>(usage.ru_maxrss) / 1024);  // ru_maxrss: KiB on Linux
  if (r == 0) {
    me.say("done: bands 0..%d (%zu coefficients) of %s on %d rank(s) in %.2f s", B, cumulative_size(B),
           flags.mesh.c_str(), P, me.seconds());
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  MPI_Init(&argc, &argv);
  const Rank me;
  Flags flags;
  CLI::App app{"chihat-fill: bands 0..B of a model's exact Fourier coefficients computed on MPI ranks\n"
               "(run alone or under mpirun -np N) and written to a chihat-server cache directory or a band file."};
  app.add_option("MESH", flags.mesh, "Mesh file (.obj .off .ply .stl), a closed solid")->required();
  app.add_option("--to", flags.to, "Last band B (bands 0..B)")->required()->check(CLI::Range(0, kMaxSupportedBand));
  auto* dir = app.add_option("--cache-dir", flags.cache_dir,
                             "Write every band into this chihat-server --cache-dir (created if missing)");
  auto* out = app.add_option("-o,--output", flags.output, "Write bands 0..B into this band file (.chb), from rank 0");
  dir->excludes(out);
  out->excludes(dir);
  app.add_option("--threads", flags.threads, "Threads per rank (0: the machine's cores / ranks on it)")
      ->check(CLI::Range(0, 1024))
      ->capture_default_str();
  app.add_option("--tolerance", flags.tolerance,
                 "Full-spectrum fills: max error relative to V/L^3 (0: exact engine only), as the server's planner")
      ->check(CLI::Range(0.0, 1e-3))
      ->capture_default_str();
  app.add_option("--spectrum-max-band", flags.spectrum_max_band, "Largest B filled by a full spectrum")
      ->check(CLI::Range(0, 160))
      ->capture_default_str();
  app.add_option("--engine", flags.engine,
                 "auto: the server's band planner cost model; exact: ExactFrameEngine; spectrum: SpectrumEngine")
      ->check(CLI::IsMember({"auto", "exact", "spectrum"}))
      ->capture_default_str();
  app.add_flag("--measure-fft", flags.measure_fft, "Plan the spectrum's FFT with FFTW_MEASURE (seconds of planning)");
  auto* redis = app.add_option("--redis", flags.redis_url,
                                "Also (or only) write every band into the replicas' shared band store: "
                                "redis://HOST:PORT[/DB] or unix:///path.sock (docs/scaling.md)");
  redis->excludes(out);
  out->excludes(redis);
  app.add_option("--band-key-file", flags.band_key_file,
                 "The servers' --band-key-file: the bands written to --cache-dir and --redis carry its HMAC, so a "
                 "keyed chihat-server serves them (-o model files carry none)");
  int rc = 0;
  try {
    app.parse(argc, argv);
    if (flags.cache_dir.empty() && flags.output.empty() && flags.redis_url.empty()) {
      throw CLI::RequiredError("--cache-dir, --redis or -o");
    }
    if (!flags.band_key_file.empty() && flags.cache_dir.empty() && flags.redis_url.empty()) {
      throw CLI::ValidationError("--band-key-file", "keys the bands of --cache-dir and --redis; -o writes a model "
                                                    "file, which carries no MAC");
    }
#ifndef CHIHAT_HAVE_REDIS
    if (!flags.redis_url.empty()) throw CLI::ValidationError("--redis", "this chihat-fill was built without hiredis");
#endif
    if (flags.engine == "spectrum" && (flags.tolerance <= 0 || flags.to < 1 || flags.to > SpectrumEngine::kMaxBand)) {
      throw CLI::ValidationError("--engine spectrum", "needs --tolerance > 0 and 1 <= --to <= " +
                                                          std::to_string(SpectrumEngine::kMaxBand));
    }
  } catch (const CLI::ParseError& e) {
    // Every rank parses the same arguments; only rank 0 speaks. --help exits 0, usage errors 2.
    if (me.rank() == 0) {
      rc = app.exit(e);
    } else {
      rc = e.get_exit_code();
    }
    MPI_Finalize();
    return rc == 0 ? 0 : kExitUsage;
  }
  try {
    rc = run(flags, me);
  } catch (const std::exception& e) {
    // Outside the collective checks (MPI itself, say): the other ranks may be waiting in a
    // collective, so the job is ended here, with this rank's cause.
    std::fprintf(stderr, "chihat-fill: rank %d: fatal: %s; aborting the job\n", me.rank(), e.what());
    MPI_Abort(MPI_COMM_WORLD, kExitFailed);
  }
  MPI_Finalize();
  return rc;
}
