// Shared plumbing of the lfsrecon subcommands: the options every subcommand takes, the stage timer,
// the JSON run report (a stable interface: keys are only ever added, never renamed), peak-memory
// probes, byte-size parsing and the progress line on stderr.
// Thread-safety: RunReport is used by one thread at a time; ProgressBar is safe to update from
// several threads (batch inputs running concurrently).
#pragma once
#include <CLI/CLI.hpp>
#include <chrono>
#include <cstdint>
#include <functional>
#include <limits>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "lfsrecon/io/point_cloud_io.hpp"

namespace lfsrecon::cli {

struct SharedOptions {
  int threads = 0;          ///< 0: all cores
  bool quiet = false;
  std::string report_path;  ///< "" none, "-" stdout
};

/// Collects per-stage wall times and command-specific fields for the JSON report.
class RunReport {
 public:
  explicit RunReport(std::string command);

  /// Times f() as stage `name` (names follow the pipeline: read, knn, lfs, graph, ..., write).
  template <typename F>
  decltype(auto) stage(const std::string& name, F&& f) {
    const auto t0 = std::chrono::steady_clock::now();
    struct Record {
      RunReport* self; std::string name; std::chrono::steady_clock::time_point t0;
      ~Record() { self->add_stage(name, std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count()); }
    } record{this, name, t0};
    return f();
  }
  /// Records a stage; its peak_rss_bytes is the process's high-water mark now (after the stage).
  void add_stage(const std::string& name, double seconds);
  void add_stage(const std::string& name, double seconds, std::uint64_t peak_rss);

  nlohmann::json& fields() { return fields_; }
  void set_points(std::uint64_t n) { fields_["points"] = n; }
  void set_input_diagnostics(const std::string& path, const ReadResult& r);

  /// The whole report; status "ok" or "error" with the message.
  [[nodiscard]] nlohmann::json to_json(int threads, const std::string& error) const;

 private:
  std::string command_;
  std::chrono::steady_clock::time_point start_;
  std::uint64_t stage_peak_ = 0;  // running maximum: the kernel's RSS counters are not exactly monotone
  nlohmann::json stages_ = nlohmann::json::array();
  nlohmann::json fields_ = nlohmann::json::object();
};

/// Peak resident set size of this process in bytes: VmHWM of /proc/self/status (which
/// reset_peak_rss can lower), else getrusage's lifetime maximum.
std::uint64_t peak_rss_bytes();

/// Lowers the high-water mark to the current RSS (Linux >= 4.0, /proc/self/clear_refs), so that
/// the next peak_rss_bytes() measures one batch input alone. Returns false where unsupported.
bool reset_peak_rss();

/// "123", "64K", "512M", "1.5G", "2T", also with a trailing "B" or "iB" ("512MiB", "1GB"); binary
/// multiples (K = 1024). Case-insensitive. nullopt for anything else, 0 or an overflow.
std::optional<std::uint64_t> parse_byte_size(std::string_view text);

/// "1.50 GiB", "312.0 MiB", "900 B": for messages.
std::string format_bytes(std::uint64_t bytes);

/// Adds --threads, --quiet and --report to a subcommand.
void add_shared_options(CLI::App& sub, SharedOptions& opts);

/// Option check: a finite number in [lo, hi] (hi infinite: >= lo). CLI11's Range and
/// NonNegativeNumber let "nan" through (every comparison with it is false), and for "inf" their
/// message printed DBL_MAX in full.
CLI::Validator finite_in(double lo, double hi = std::numeric_limits<double>::infinity());

/// Prints a progress/info line on stderr unless quiet.
void info(const SharedOptions& opts, const std::string& line);

/// Worker count a command runs with: opts.threads, or all cores when 0.
int resolve_threads(const SharedOptions& opts);

/// Runs f() on exactly `threads` threads: in a task arena of that size, and above the machine's
/// core count with a scoped tbb::global_control that lets that many threads in (an arena alone gets
/// at most cores - 1 workers: `--threads 3` on 2 cores ran on 2, and TBB printed a warning).
void run_with_exact_threads(int threads, const std::function<void()>& f);

/// Refuses (Error(io) naming the path) a --report file that cannot be written, before any work.
void check_report_path(const SharedOptions& opts);

/// Writes the report to opts.report_path: nothing when empty, stdout for "-", else atomically (a
/// failed write leaves an existing report untouched). Throws Error(io).
void write_report(const SharedOptions& opts, const nlohmann::json& j);

/// A subcommand body: fills the report, throws lfsrecon::Error (or std::exception) on failure.
using CommandBody = std::function<void(RunReport&)>;

/// Runs body inside a task arena of opts.threads workers, writes the report (also on error) and
/// returns the process exit status: 0 ok, 1 error (one line "lfsrecon: error: ..." on stderr).
/// An unwritable --report path is refused before body runs.
int run_command(const std::string& name, const SharedOptions& opts, const CommandBody& body);

/// The progress line of long runs on stderr: label, stage, percent, rate in points/s and the time
/// left, for one or several tasks (batch inputs) weighted by their point counts. On a terminal the
/// line is redrawn in place (at most 10 times a second, and on every stage change); otherwise one
/// line is printed per stage change. Disabled: every call is a no-op.
class ProgressBar {
 public:
  /// Enabled when !quiet and (forced or stderr is a terminal).
  ProgressBar(const SharedOptions& opts, bool forced);
  ProgressBar(const ProgressBar&) = delete;
  ProgressBar& operator=(const ProgressBar&) = delete;
  ~ProgressBar();

  [[nodiscard]] bool enabled() const noexcept { return enabled_; }
  /// Declares the tasks to come (their point counts may be updated by start()).
  void set_tasks(std::size_t tasks);
  /// Task `task` will have about `points` points (weights it before it starts).
  void plan(std::size_t task, std::uint64_t points);
  /// Task `task` starts with `points` points; `label` prefixes its line (e.g. "[2/3] scan.ply").
  void start(std::size_t task, std::string label, std::uint64_t points);
  /// Task `task` is in `stage` with `fraction` of its work done.
  void update(std::size_t task, std::string_view stage, double fraction);
  /// Task `task` is finished (done or failed): it counts as complete.
  void finish(std::size_t task);
  /// Prints a whole line (an info or error line) without mangling the progress line.
  void print_line(const std::string& line);
  /// Erases the progress line (terminal). Further updates redraw it.
  void clear();

 private:
  struct Task {
    std::string label;
    std::uint64_t points = 0;
    double fraction = 0;
    bool started = false, done = false;
  };
  void draw_locked(std::size_t task, std::string_view stage, bool stage_changed);

  bool enabled_ = false, terminal_ = false, drawn_ = false;
  std::mutex mutex_;
  std::vector<Task> tasks_;
  std::string last_key_;
  std::chrono::steady_clock::time_point start_, last_draw_;
};

/// A registered subcommand and what to run when the command line chose it.
struct Subcommand {
  CLI::App* app = nullptr;
  std::function<int()> run;
};

/// Subcommand registration (one per file cmd_<name>.cpp).
Subcommand register_info(CLI::App& app);
Subcommand register_knn(CLI::App& app);
Subcommand register_sample(CLI::App& app);
Subcommand register_lfs(CLI::App& app);
Subcommand register_eval(CLI::App& app);
Subcommand register_reconstruct(CLI::App& app);

}  // namespace lfsrecon::cli
