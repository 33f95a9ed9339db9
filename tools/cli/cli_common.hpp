// Shared plumbing of the lfsrecon subcommands: the options every subcommand takes, the stage timer
// and the JSON run report (a stable interface: keys are only ever added, never renamed).
#pragma once
#include <CLI/CLI.hpp>
#include <chrono>
#include <cstdint>
#include <functional>
#include <nlohmann/json.hpp>
#include <string>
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
  void add_stage(const std::string& name, double seconds);

  nlohmann::json& fields() { return fields_; }
  void set_points(std::uint64_t n) { fields_["points"] = n; }
  void set_input_diagnostics(const std::string& path, const ReadResult& r);

  /// The whole report; status "ok" or "error" with the message.
  [[nodiscard]] nlohmann::json to_json(int threads, const std::string& error) const;

 private:
  std::string command_;
  std::chrono::steady_clock::time_point start_;
  nlohmann::json stages_ = nlohmann::json::array();
  nlohmann::json fields_ = nlohmann::json::object();
};

/// Peak resident set size of this process in bytes (getrusage).
std::uint64_t peak_rss_bytes();

/// Adds --threads, --quiet and --report to a subcommand.
void add_shared_options(CLI::App& sub, SharedOptions& opts);

/// Prints a progress/info line on stderr unless quiet.
void info(const SharedOptions& opts, const std::string& line);

/// A subcommand body: fills the report, throws lfsrecon::Error (or std::exception) on failure.
using CommandBody = std::function<void(RunReport&)>;

/// Runs body inside a task arena of opts.threads workers, writes the report (also on error) and
/// returns the process exit status: 0 ok, 1 error (one line "lfsrecon: error: ..." on stderr).
int run_command(const std::string& name, const SharedOptions& opts, const CommandBody& body);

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
