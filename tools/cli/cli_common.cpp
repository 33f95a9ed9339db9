// Shared plumbing of the subcommands: report, timing, threads, peak memory, byte sizes, progress
// line and error reporting.
#include "cli_common.hpp"

#include <sys/resource.h>
#include <unistd.h>

#include <tbb/global_control.h>
#include <tbb/info.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <limits>

#include "lfsrecon/core/error.hpp"
#include "lfsrecon/core/parallel.hpp"
#include "lfsrecon/core/version.hpp"
#include "lfsrecon/io/atomic_file.hpp"

namespace lfsrecon::cli {

RunReport::RunReport(std::string command) : command_(std::move(command)), start_(std::chrono::steady_clock::now()) {}

void RunReport::add_stage(const std::string& name, double seconds) { add_stage(name, seconds, peak_rss_bytes()); }

void RunReport::add_stage(const std::string& name, double seconds, std::uint64_t peak_rss) {
  stage_peak_ = std::max(stage_peak_, peak_rss);
  stages_.push_back({{"name", name}, {"seconds", seconds}, {"peak_rss_bytes", stage_peak_}});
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
  j["peak_rss_bytes"] = std::max(stage_peak_, peak_rss_bytes());
  j["status"] = error.empty() ? "ok" : "error";
  if (!error.empty()) j["error"] = error;
  return j;
}

std::uint64_t peak_rss_bytes() {
  // VmHWM rather than ru_maxrss: only the former is lowered by reset_peak_rss.
  if (std::FILE* f = std::fopen("/proc/self/status", "r")) {
    char line[256];
    unsigned long long kib = 0;
    bool found = false;
    while (std::fgets(line, sizeof line, f))
      if (std::sscanf(line, "VmHWM: %llu kB", &kib) == 1) {
        found = true;
        break;
      }
    std::fclose(f);
    if (found) return static_cast<std::uint64_t>(kib) * 1024u;
  }
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return static_cast<std::uint64_t>(usage.ru_maxrss) * 1024u;  // Linux reports KiB
}

bool reset_peak_rss() {
  std::FILE* f = std::fopen("/proc/self/clear_refs", "w");
  if (!f) return false;
  const bool ok = std::fputs("5", f) >= 0;
  return std::fclose(f) == 0 && ok;
}

std::optional<std::uint64_t> parse_byte_size(std::string_view text) {
  std::size_t i = 0;
  while (i < text.size() && (std::isdigit(static_cast<unsigned char>(text[i])) || text[i] == '.')) ++i;
  if (i == 0) return std::nullopt;
  double value = 0;
  try {
    std::size_t used = 0;
    value = std::stod(std::string(text.substr(0, i)), &used);
    if (used != i) return std::nullopt;
  } catch (const std::exception&) {
    return std::nullopt;
  }
  std::string suffix;
  for (char ch : text.substr(i)) suffix += static_cast<char>(std::toupper(static_cast<unsigned char>(ch)));
  double scale = 1;
  std::string_view unit = suffix;
  if (!unit.empty() && std::string_view("KMGT").find(unit[0]) != std::string_view::npos) {
    for (char u : std::string_view("KMGT")) {
      scale *= 1024.0;
      if (u == unit[0]) break;
    }
    unit.remove_prefix(1);
    if (unit == "IB" || unit == "B") unit = {};
  } else if (unit == "B") {
    unit = {};
  }
  if (!unit.empty()) return std::nullopt;
  const double bytes = std::floor(value * scale);
  if (!(bytes >= 1) || bytes >= 1.8e19) return std::nullopt;
  return static_cast<std::uint64_t>(bytes);
}

std::string format_bytes(std::uint64_t bytes) {
  const char* units[] = {"B", "KiB", "MiB", "GiB", "TiB"};
  double v = static_cast<double>(bytes);
  int u = 0;
  while (v >= 1024.0 && u < 4) {
    v /= 1024.0;
    ++u;
  }
  char buf[64];
  if (u == 0)
    std::snprintf(buf, sizeof buf, "%llu B", static_cast<unsigned long long>(bytes));
  else
    std::snprintf(buf, sizeof buf, "%.*f %s", v < 10 ? 2 : 1, v, units[u]);
  return buf;
}

void add_shared_options(CLI::App& sub, SharedOptions& opts) {
  sub.add_option("--threads", opts.threads, "Worker threads (default: all cores)")->check(CLI::NonNegativeNumber);
  sub.add_flag("--quiet", opts.quiet, "No progress or summary lines on stderr");
  sub.add_option("--report", opts.report_path, "Write a JSON run report to FILE ('-' for stdout)");
}

void info(const SharedOptions& opts, const std::string& line) {
  if (!opts.quiet) std::cerr << line << '\n';
}

int resolve_threads(const SharedOptions& opts) {
  return opts.threads > 0 ? opts.threads : tbb::info::default_concurrency();
}

CLI::Validator finite_in(double lo, double hi) {
  const std::string range = std::isinf(hi) ? ">= " + CLI::detail::to_string(lo)
                                           : "in [" + CLI::detail::to_string(lo) + ", " + CLI::detail::to_string(hi) + "]";
  return CLI::Validator(
      [lo, hi, range](std::string& text) -> std::string {
        double v = 0;
        std::size_t used = 0;
        try {
          v = std::stod(text, &used);
        } catch (const std::exception&) {
          used = 0;
        }
        if (used == 0 || used != text.size() || !std::isfinite(v) || v < lo || v > hi)
          return "Value " + text + " is not a finite number " + range;
        return {};
      },
      "FINITE " + range);
}

void run_with_exact_threads(int threads, const std::function<void()>& f) {
  std::optional<tbb::global_control> allow;
  if (threads > tbb::info::default_concurrency())
    allow.emplace(tbb::global_control::max_allowed_parallelism, static_cast<std::size_t>(threads));
  lfsrecon::run_with_threads(threads, f);
}

void check_report_path(const SharedOptions& opts) {
  if (!opts.report_path.empty() && opts.report_path != "-") check_writable(opts.report_path);
}

void write_report(const SharedOptions& opts, const nlohmann::json& j) {
  if (opts.report_path.empty()) return;
  const std::string text = j.dump(2) + "\n";
  if (opts.report_path == "-") {
    std::cout << text << std::flush;
    if (!std::cout) throw Error(ErrorCode::io, "cannot write the report to stdout");
    return;
  }
  write_file_atomically(opts.report_path, [&](AtomicFileWriter& out) { out.write(text); });
}

int run_command(const std::string& name, const SharedOptions& opts, const CommandBody& body) {
  RunReport report(name);
  const int threads = resolve_threads(opts);
  std::string error;
  try {
    check_report_path(opts);
  } catch (const std::exception& e) {
    std::cerr << "lfsrecon: error: " << e.what() << '\n';
    return 1;
  }
  try {
    run_with_exact_threads(threads, [&] { body(report); });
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

// ---- progress line ----

namespace {

std::string format_duration(double seconds) {
  if (!std::isfinite(seconds) || seconds < 0) return "?";
  const auto s = static_cast<unsigned long long>(seconds + 0.5);
  char buf[48];
  if (s >= 3600)
    std::snprintf(buf, sizeof buf, "%llu:%02llu:%02llu", s / 3600, (s / 60) % 60, s % 60);
  else
    std::snprintf(buf, sizeof buf, "%llu:%02llu", s / 60, s % 60);
  return buf;
}

std::string format_rate(double points_per_second) {
  char buf[48];
  if (points_per_second >= 1e6)
    std::snprintf(buf, sizeof buf, "%.2f M points/s", points_per_second / 1e6);
  else if (points_per_second >= 1e3)
    std::snprintf(buf, sizeof buf, "%.1f k points/s", points_per_second / 1e3);
  else
    std::snprintf(buf, sizeof buf, "%.0f points/s", points_per_second);
  return buf;
}

}  // namespace

ProgressBar::ProgressBar(const SharedOptions& opts, bool forced)
    : terminal_(isatty(STDERR_FILENO) != 0), start_(std::chrono::steady_clock::now()), last_draw_(start_) {
  enabled_ = !opts.quiet && (forced || terminal_);
}

ProgressBar::~ProgressBar() { clear(); }

void ProgressBar::set_tasks(std::size_t tasks) {
  if (!enabled_) return;
  std::lock_guard lock(mutex_);
  tasks_.assign(tasks, Task{});
}

void ProgressBar::plan(std::size_t task, std::uint64_t points) {
  if (!enabled_) return;
  std::lock_guard lock(mutex_);
  if (task >= tasks_.size()) tasks_.resize(task + 1);
  tasks_[task].points = points;
}

void ProgressBar::start(std::size_t task, std::string label, std::uint64_t points) {
  if (!enabled_) return;
  std::lock_guard lock(mutex_);
  if (task >= tasks_.size()) tasks_.resize(task + 1);
  Task& t = tasks_[task];
  t.label = std::move(label);
  t.points = points;
  t.fraction = 0;
  t.started = true;
}

void ProgressBar::update(std::size_t task, std::string_view stage, double fraction) {
  if (!enabled_) return;
  std::lock_guard lock(mutex_);
  if (task >= tasks_.size()) return;
  tasks_[task].fraction = std::clamp(fraction, 0.0, 1.0);
  const std::string key = std::to_string(task) + '\n' + std::string(stage);
  const bool changed = key != last_key_;
  last_key_ = key;
  draw_locked(task, stage, changed);
}

void ProgressBar::finish(std::size_t task) {
  if (!enabled_) return;
  std::lock_guard lock(mutex_);
  if (task < tasks_.size()) {
    tasks_[task].done = true;
    tasks_[task].fraction = 1.0;
  }
}

void ProgressBar::print_line(const std::string& line) {
  std::lock_guard lock(mutex_);
  if (drawn_ && terminal_) std::fputs("\r\033[K", stderr);
  drawn_ = false;
  std::fputs(line.c_str(), stderr);
  std::fputc('\n', stderr);
  std::fflush(stderr);
}

void ProgressBar::clear() {
  if (!enabled_) return;
  std::lock_guard lock(mutex_);
  if (drawn_ && terminal_) {
    std::fputs("\r\033[K", stderr);
    std::fflush(stderr);
  }
  drawn_ = false;
}

void ProgressBar::draw_locked(std::size_t task, std::string_view stage, bool stage_changed) {
  const auto now = std::chrono::steady_clock::now();
  // A terminal redraws in place, throttled; a log gets one line per stage.
  if (terminal_ ? (!stage_changed && now - last_draw_ < std::chrono::milliseconds(100)) : !stage_changed) return;
  last_draw_ = now;
  double total = 0, done = 0;
  for (const Task& t : tasks_) {
    total += static_cast<double>(t.points);
    done += static_cast<double>(t.points) * (t.done ? 1.0 : t.fraction);
  }
  const double overall = total > 0 ? done / total : tasks_[task].fraction;
  const double elapsed = std::chrono::duration<double>(now - start_).count();
  std::string line = tasks_[task].label;
  if (!line.empty()) line += ' ';
  char pct[32];
  std::snprintf(pct, sizeof pct, "%-10.*s %5.1f%%", static_cast<int>(stage.size()), stage.data(), 100.0 * overall);
  line += pct;
  if (elapsed > 0 && done > 0) line += "  " + format_rate(done / elapsed);
  if (overall > 0.01 && overall < 1.0) line += "  " + format_duration(elapsed * (1.0 - overall) / overall) + " left";
  if (terminal_) {
    std::fputs("\r\033[K", stderr);
    std::fputs(line.c_str(), stderr);
    drawn_ = true;
  } else {
    std::fputs(line.c_str(), stderr);
    std::fputc('\n', stderr);
  }
  std::fflush(stderr);
}

}  // namespace lfsrecon::cli
