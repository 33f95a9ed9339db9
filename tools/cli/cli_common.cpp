// Shared plumbing of the subcommands: report, timing, threads, error reporting.
#include "cli_common.hpp"

#include <sys/resource.h>

#include <cstdio>
#include <fstream>
#include <iostream>

#include "lfsrecon/core/error.hpp"
#include "lfsrecon/core/parallel.hpp"
#include "lfsrecon/core/version.hpp"

namespace lfsrecon::cli {

RunReport::RunReport(std::string command) : command_(std::move(command)), start_(std::chrono::steady_clock::now()) {}

void RunReport::add_stage(const std::string& name, double seconds) {
  stages_.push_back({{"name", name}, {"seconds", seconds}});
}

void RunReport::set_input_diagnostics(const std::string& path, const ReadResult& r) {
  fields_["input"] = path;
  fields_["points"] = r.cloud.size();
  fields_["non_finite_points"] = r.non_finite.size();
  fields_["faces_skipped"] = r.faces_skipped;
}

nlohmann::json RunReport::to_json(int threads, const std::string& error) const {
  nlohmann::json j = fields_;
  j["command"] = command_;
  j["version"] = std::string(lfsrecon::version());
  if (!j.contains("points")) j["points"] = 0;
  j["threads"] = threads;
  j["stages"] = stages_;
  j["total_seconds"] = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  j["peak_rss_bytes"] = peak_rss_bytes();
  j["status"] = error.empty() ? "ok" : "error";
  if (!error.empty()) j["error"] = error;
  return j;
}

std::uint64_t peak_rss_bytes() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return static_cast<std::uint64_t>(usage.ru_maxrss) * 1024u;  // Linux reports KiB
}

void add_shared_options(CLI::App& sub, SharedOptions& opts) {
  sub.add_option("--threads", opts.threads, "Worker threads (default: all cores)")->check(CLI::NonNegativeNumber);
  sub.add_flag("--quiet", opts.quiet, "No progress or summary lines on stderr");
  sub.add_option("--report", opts.report_path, "Write a JSON run report to FILE ('-' for stdout)");
}

void info(const SharedOptions& opts, const std::string& line) {
  if (!opts.quiet) std::cerr << line << '\n';
}

namespace {

void write_report(const SharedOptions& opts, const nlohmann::json& j) {
  if (opts.report_path.empty()) return;
  const std::string text = j.dump(2) + "\n";
  if (opts.report_path == "-") {
    std::cout << text << std::flush;
    return;
  }
  std::ofstream out(opts.report_path, std::ios::binary | std::ios::trunc);
  out << text;
  out.close();
  if (!out) throw Error(ErrorCode::io, opts.report_path + ": cannot write the report");
}

}  // namespace

int run_command(const std::string& name, const SharedOptions& opts, const CommandBody& body) {
  RunReport report(name);
  const int threads = opts.threads > 0 ? opts.threads : tbb::info::default_concurrency();
  std::string error;
  try {
    lfsrecon::run_with_threads(threads, [&] { body(report); });
  } catch (const std::bad_alloc&) {
    error = "out of memory";
  } catch (const std::exception& e) {
    error = e.what();
  }
  try {
    write_report(opts, report.to_json(threads, error));
  } catch (const std::exception& e) {
    if (error.empty()) error = e.what();
  }
  if (!error.empty()) {
    std::cerr << "lfsrecon: error: " << error << '\n';
    return 1;
  }
  return 0;
}

}  // namespace lfsrecon::cli
