// lfsrecon reconstruct INPUT... -o OUT [-k K] [--c C] [--hops H] [--format ply|off|obj]
//                      [--max-memory BYTES] [--jobs J] [--progress]
// The whole pipeline: a triangle mesh whose vertices are the input points (file order; points
// dropped for non-finite coordinates are not in the file's vertex list) and whose boundary loops are
// the surface's. The report carries per-stage times and peak memory, counts and every stage's
// diagnostics.
// One input and -o naming a file (not an existing folder, no trailing '/'): that file is written.
// Otherwise batch mode: -o names a folder (created if missing), each input INPUT gives
// OUT/<stem of INPUT>.<--format>; inputs run one after another (--jobs 1, the default) each on all
// threads, or up to J at a time on the shared arena. A failing input is reported on stderr
// ("lfsrecon: error: <input>: ...") and skipped; the exit status is 1 when any input failed.
// The --report file then holds a summary with one report per input under "reports".
// Everything that can be checked before the work is checked first: option values, output
// extension, writable outputs and report, name collisions, the memory budget.
#include <tbb/task_arena.h>
#include <tbb/task_group.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#ifdef __GLIBC__
#include <malloc.h>
#endif

#include "cli_common.hpp"
#include "lfsrecon/core/error.hpp"
#include "lfsrecon/core/parallel.hpp"
#include "lfsrecon/core/version.hpp"
#include "lfsrecon/mesh/reconstruct.hpp"
#include "point_count.hpp"

namespace lfsrecon::cli {
namespace {
namespace fs = std::filesystem;

// Memory model of one reconstruction, fitted to the peak RSS (/usr/bin/time -v) of `lfsrecon
// reconstruct --threads 2` on jittered-grid torus samples (bench_memory --generate, float xyz),
// 2026-12-13: 283 MB at 1e6 points, 2.77 GB at 1e7 (283 B/point), the peak in the reinsertion
// stage; the kNN stage's (12 bytes per neighbour: u32 index + f64 distance, alive until the graph)
// is 270 B/point at k = 16 and overtakes it for larger k. So
// peak = kBaseBytes + n * (kBytesPerPoint + kBytesPerPointPerK * max(k - 16, 0)), about 10% over
// the measurement, so that a refused input really would not fit.
constexpr double kBaseBytes = 16.0 * 1024 * 1024;
constexpr double kBytesPerPoint = 320.0;
constexpr double kBytesPerPointPerK = 12.0;

struct ReconstructArgs {
  SharedOptions shared;
  std::vector<std::string> inputs;
  std::string output, method = "wspd", format = "ply", max_memory;
  std::size_t k = 16;
  double c = 2.5;
  unsigned hops = 3, jobs = 1;
  bool progress = false;
  std::uint64_t budget = 0;  // parsed --max-memory, 0 = none
};

std::uint64_t memory_estimate(std::uint64_t points, std::size_t k) {
  const double per_point = kBytesPerPoint + kBytesPerPointPerK * std::max(static_cast<double>(k) - 16.0, 0.0);
  return static_cast<std::uint64_t>(kBaseBytes + static_cast<double>(points) * per_point);
}

// Refuses an input whose estimate exceeds the budget; records the estimate in the report.
void check_budget(const ReconstructArgs& args, const std::string& input, std::uint64_t points, bool from_header,
                  RunReport& report) {
  const std::uint64_t estimate = memory_estimate(points, args.k);
  report.fields()["memory_estimate_bytes"] = estimate;
  if (args.budget == 0 || estimate <= args.budget) return;
  throw Error(ErrorCode::resource, input + ": needs about " + format_bytes(estimate) + " (" + std::to_string(points) +
                                       " points" + (from_header ? " announced" : "") + ", k = " + std::to_string(args.k) +
                                       ") but --max-memory is " + format_bytes(args.budget) + "; not started");
}

// glibc raises its mmap threshold to the size of each large block freed (up to 32 MiB), after
// which blocks of a few MiB (per-block and per-thread scratch of the stages) come from the heap
// and the arenas and stay resident after they are freed: 50 bytes per point of the peak at 1e6
// points (338 -> 294 B/point VmHWM, torus, 2 threads). A fixed threshold keeps every block of
// 1 MiB or more in its own mapping, returned to the system when freed. Process-wide, which suits
// the CLI (the library itself never changes global state).
void return_large_blocks_to_the_system() {
#ifdef __GLIBC__
  mallopt(M_MMAP_THRESHOLD, 1 << 20);
#endif
}

std::string lower_extension(const std::string& path) {
  std::string ext = fs::path(path).extension().string();
  for (char& ch : ext) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
  return ext;
}

void check_mesh_extension(const std::string& output) {
  const std::string ext = lower_extension(output);
  if (ext != ".ply" && ext != ".off" && ext != ".obj")
    throw Error(ErrorCode::invalid_argument, "cannot write '" + output + "': the extension must be .ply, .off or .obj");
}

nlohmann::json diagnostics_json(const Reconstruction& r, const ReconstructArgs& args) {
  const ReconstructDiagnostics& d = r.diagnostics;
  // Keys of the first version first; every further field of the stage structs after them.
  return {
      {"points", d.points},
      {"non_finite", d.non_finite},
      {"degenerate", d.degenerate},
      {"unused_points", d.unused},
      {"excluded_points", r.excluded.size()},
      {"sites", d.sites},
      {"site_triangles", d.site_triangles},
      {"hops_used", d.hops_used},
      {"long_sides", d.long_sides},
      {"very_long_sides", d.very_long_sides},
      {"mesh_components", d.mesh_components},
      {"split_components", d.split_components},
      {"unflagged_loops", d.unflagged_loops},
      {"duplicates", d.duplicates},
      {"outliers", d.outliers},
      {"clean", {{"exact_duplicates", d.clean.exact_duplicates}, {"near_duplicates", d.clean.near_duplicates},
                 {"isolated", d.clean.isolated}, {"off_surface", d.clean.off_surface}, {"knn_passes", d.clean.knn_passes}}},
      {"knn", {{"k", args.k}, {"method", args.method}}},
      {"lfs", {{"boundary", d.lfs.boundary}, {"cut_by_hs", d.lfs.cut_by_hs}, {"degenerate", d.lfs.degenerate},
               {"uncertified", d.lfs.uncertified}, {"points", d.lfs.points}, {"ok", d.lfs.ok},
               {"failed_lemma5", d.lfs.failed_lemma5}, {"unbounded", d.lfs.unbounded},
               {"unbounded_after_hs", d.lfs.unbounded_after_hs}, {"pca_fallback", d.lfs.pca_fallback},
               {"invalid_clips", d.lfs.invalid_clips}, {"neighbours_processed", d.lfs.neighbours_processed},
               {"second_layer_clamped", d.lfs.second_layer_clamped}, {"second_layer_dropped", d.lfs.second_layer_dropped}}},
      {"graph", {{"edges", d.graph.edges}, {"mean_degree", d.graph.mean_degree}, {"max_degree", d.graph.max_degree},
                 {"isolated", d.graph.isolated}, {"queries_from_knn", d.graph.queries_from_knn},
                 {"queries_from_tree", d.graph.queries_from_tree}, {"degenerate", d.graph.degenerate}}},
      {"subsample", {{"sites", d.subsample.sites}, {"rounds", d.subsample.rounds},
                     {"isolated_sites", d.subsample.isolated_sites}, {"ball_searches", d.subsample.ball_searches}}},
      {"voronoi", {{"max_hop", d.voronoi.max_hop}, {"unreachable", d.voronoi.unreachable}, {"sites", d.voronoi.sites},
                   {"max_region_size", d.voronoi.max_region_size}}},
      {"adjacency", {{"certified_pairs", d.adjacency.certified_pairs}, {"max_degree", d.adjacency.max_degree},
                     {"sites", d.adjacency.sites}, {"witnessed_pairs", d.adjacency.witnessed_pairs},
                     {"witness_edges", d.adjacency.witness_edges}, {"unowned_points", d.adjacency.unowned_points}}},
      {"faces", {{"consensus_triangles", d.faces.consensus_triangles}, {"holes_filled", d.faces.holes_filled},
                 {"holes_not_filled", d.faces.holes_not_filled}, {"holes_kept_open", d.faces.holes_kept_open}, {"pinch_triangles_removed", d.faces.pinch_triangles_removed},
                 {"components", d.faces.components}, {"non_orientable_components", d.faces.non_orientable_components},
                 {"sites", d.faces.sites}, {"degenerate_sites", d.faces.degenerate_sites},
                 {"truncated_umbrellas", d.faces.truncated_umbrellas}, {"proposed_wedges", d.faces.proposed_wedges},
                 {"open_wedges", d.faces.open_wedges}, {"fill_triangles", d.faces.fill_triangles},
                 {"isolated_sites", d.faces.isolated_sites}, {"sites_absorbed", d.faces.sites_absorbed},
                 {"uncertified_flips", d.faces.uncertified_flips},
                 {"interior_loops", d.faces.interior_loops}}},
      {"reinsert", {{"inserted", d.reinsert.inserted}, {"boundary_attachments", d.reinsert.boundary_attachments},
                    {"duplicates", d.reinsert.duplicates}, {"locate_failures", d.reinsert.locate_failures},
                    {"flips", d.reinsert.flips}, {"triangle_splits", d.reinsert.triangle_splits},
                    {"edge_splits", d.reinsert.edge_splits}, {"walk_failures", d.reinsert.walk_failures},
                    {"attach_refusals", d.reinsert.attach_refusals}, {"clamped_locations", d.reinsert.clamped_locations},
                    {"vertex_hits", d.reinsert.vertex_hits}, {"unowned", d.reinsert.unowned},
                    {"flips_refused_existing", d.reinsert.flips_refused_existing},
                    {"flips_refused_fold", d.reinsert.flips_refused_fold}, {"seam_moves", d.reinsert.seam_moves},
                    {"flip_cap_reached", d.reinsert.flip_cap_reached}, {"ears_closed", d.reinsert.ears_closed},
                    {"long_edge_flips", d.reinsert.long_edge_flips}, {"fold_flips", d.reinsert.fold_flips},
                    {"attach_fallbacks", d.reinsert.attach_fallbacks},
                    {"boundary_splits", d.reinsert.boundary_splits}, {"regions", d.reinsert.regions},
                    {"deferred", d.reinsert.deferred}, {"deferred_twice", d.reinsert.deferred_twice},
                    {"peeled", d.reinsert.peeled}}},
  };
}

// One input to one output, filling `report`. Throws on any failure; the output then is untouched.
// `progress_task`: this input's slot in the progress bar.
// `prechecked`: the caller already checked the output and the announced size (batch pre-pass).
void reconstruct_one(const ReconstructArgs& args, const std::string& input, const std::string& output, RunReport& report,
                     ProgressBar& bar, std::size_t progress_task, const std::string& label, bool quiet, bool prechecked) {
  report.fields()["input"] = input;
  report.fields()["output"] = output;
  if (!prechecked) {
    check_mesh_extension(output);
    check_writable(output);
    if (const auto announced = peek_point_count(input)) check_budget(args, input, *announced, true, report);
  }
  ReadResult in = report.stage("read", [&] { return read_point_cloud(input); });
  report.set_input_diagnostics(input, in);
  check_budget(args, input, in.cloud.size(), false, report);
  // Only the coordinates are read from here on: the file's normals and extra properties (up to
  // 60 bytes per point for a `lfsrecon sample` file) would otherwise stay alive through the run.
  std::vector<float>().swap(in.cloud.normals);
  std::vector<VertexProperty>().swap(in.cloud.properties);

  ReconstructOptions options;
  options.knn.k = args.k;
  options.knn.method = args.method == "kdtree" ? KnnMethod::kdtree : KnnMethod::wspd;
  options.graph.c = args.c;
  options.hops = args.hops;
  // Peak RSS at the end of each library stage: sampled when the next stage (or "done") begins.
  std::map<std::string, std::uint64_t, std::less<>> stage_peak;
  std::string current;
  const std::size_t points = in.cloud.size();
  bar.start(progress_task, label, points);
  options.progress = [&](std::string_view stage, double fraction) {
    if (stage != current) {
      if (!current.empty()) stage_peak[current] = peak_rss_bytes();
      current = std::string(stage);
    }
    bar.update(progress_task, stage, fraction);
    return true;
  };
  // Handed over: the library frees the coordinates once it has its working copy (the memory peak
  // comes later, in the kNN stage).
  const Reconstruction r = reconstruct(std::move(in.cloud.xyz), options);
  if (!current.empty()) stage_peak[current] = peak_rss_bytes();
  for (const StageTime& s : r.stages) {
    const auto it = stage_peak.find(s.name);
    report.add_stage(s.name, s.seconds, it != stage_peak.end() ? it->second : peak_rss_bytes());
  }
  bar.update(progress_task, "write", 1.0);
  report.stage("write", [&] { write_mesh(output, r.mesh); });
  bar.finish(progress_task);
  auto& f = report.fields();
  f["k"] = args.k;
  f["c"] = args.c;
  f["hops"] = args.hops;
  f["triangles"] = r.mesh.triangle_count();
  f["boundary_loops"] = r.boundary_loops.size();
  f["orientable"] = r.orientable;
  f["diagnostics"] = diagnostics_json(r, args);
  // The file's vertex list leaves such points out (the library never sees them), so the library's
  // warnings cannot name them: the user is told here, with the first few elements.
  std::vector<std::string> warnings = r.warnings;
  if (const std::size_t dropped = in.non_finite.size(); dropped > 0) {
    std::string which;
    for (std::size_t i = 0; i < std::min<std::size_t>(dropped, 5); ++i)
      which += (i ? ", " : "") + std::to_string(in.non_finite[i]);
    if (dropped > 5) which += ", ...";
    warnings.push_back(std::to_string(dropped) + (dropped == 1 ? " input point" : " input points") +
                       " with a NaN or infinite coordinate " + (dropped == 1 ? "was" : "were") +
                       " dropped and " + (dropped == 1 ? "is" : "are") + " not in the mesh's vertex list (0-based " +
                       (dropped == 1 ? "element " : "elements ") + which + " of " + input +
                       "; report field non_finite_points)");
  }
  f["warnings"] = warnings;
  if (!quiet)
    for (const std::string& w : warnings) bar.print_line("reconstruct: " + label + (label.empty() ? "" : ": ") + "warning: " + w);
  if (!quiet)
    bar.print_line("reconstruct: " + label + (label.empty() ? "" : ": ") + std::to_string(points) + " points -> " +
                   std::to_string(r.mesh.triangle_count()) + " triangles, " + std::to_string(r.boundary_loops.size()) +
                   " boundary loops, " + (r.orientable ? "orientable" : "non-orientable") + ", written to " + output);
}

std::string error_message(const std::exception_ptr& e) {
  try {
    std::rethrow_exception(e);
  } catch (const std::bad_alloc&) {
    return "out of memory";
  } catch (const std::exception& ex) {
    return ex.what();
  } catch (...) {
    return "unknown error";
  }
}

bool is_folder_target(const ReconstructArgs& args) {
  if (args.inputs.size() > 1) return true;
  if (!args.output.empty() && args.output.back() == '/') return true;
  std::error_code ec;
  return fs::is_directory(args.output, ec);
}

int run_single(const ReconstructArgs& args) {
  return run_command("reconstruct", args.shared, [&](RunReport& report) {
    ProgressBar bar(args.shared, args.progress);
    bar.set_tasks(1);
    reconstruct_one(args, args.inputs[0], args.output, report, bar, 0, "", true, false);
    bar.clear();
    const auto& f = report.fields();
    for (const auto& w : f["warnings"]) info(args.shared, "reconstruct: warning: " + w.get<std::string>());
    info(args.shared, "reconstruct: " + std::to_string(f["points"].get<std::uint64_t>()) + " points -> " +
                          std::to_string(f["triangles"].get<std::size_t>()) + " triangles, " +
                          std::to_string(f["boundary_loops"].get<std::size_t>()) + " boundary loops, " +
                          (f["orientable"].get<bool>() ? "orientable" : "non-orientable") + ", written to " + args.output);
  });
}

// Batch: the checks that concern the whole job first (exit 1 before any work), then every input.
int run_batch(const ReconstructArgs& args) {
  const auto t0 = std::chrono::steady_clock::now();
  const int threads = resolve_threads(args.shared);
  const std::string folder = args.output;
  const std::size_t n = args.inputs.size();
  std::vector<std::string> outputs(n);
  std::map<std::string, std::size_t> taken;
  for (std::size_t i = 0; i < n; ++i) {
    outputs[i] = (fs::path(folder) / fs::path(args.inputs[i]).stem()).string() + "." + args.format;
    if (const auto [it, fresh] = taken.emplace(outputs[i], i); !fresh) {
      std::fprintf(stderr, "lfsrecon: error: %s and %s would both be written to %s; rename one (nothing was started)\n",
                   args.inputs[it->second].c_str(), args.inputs[i].c_str(), outputs[i].c_str());
      return 1;
    }
  }

  try {
    check_report_path(args.shared);
    std::error_code ec;
    if (fs::exists(folder, ec) && !fs::is_directory(folder, ec))
      throw Error(ErrorCode::io, "cannot write into '" + folder + "': it exists and is not a folder");
    fs::create_directories(folder, ec);
    if (ec) throw Error(ErrorCode::io, "cannot create the output folder '" + folder + "': " + ec.message());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "lfsrecon: error: %s\n", e.what());
    return 1;
  }
  ProgressBar bar(args.shared, args.progress);
  bar.set_tasks(n);
  std::vector<nlohmann::json> reports(n);
  std::vector<std::string> errors(n);
  auto fail = [&](std::size_t i, const std::string& e) {
    errors[i] = e;
    bar.finish(i);
    // Messages that do not already start with the input get it in front, so every line names it.
    bar.print_line("lfsrecon: error: " + (e.rfind(args.inputs[i], 0) == 0 ? e : args.inputs[i] + ": " + e));
  };
  // Before any work: every input whose output cannot be written or that does not fit the budget is
  // reported now; the announced point counts also weight the progress line.
  std::vector<std::uint64_t> estimates(n, 0);
  for (std::size_t i = 0; i < n; ++i) {
    RunReport report("reconstruct");
    report.fields()["input"] = args.inputs[i];
    report.fields()["output"] = outputs[i];
    try {
      check_writable(outputs[i]);
      if (const auto announced = peek_point_count(args.inputs[i])) {
        bar.plan(i, *announced);
        estimates[i] = memory_estimate(*announced, args.k);
        check_budget(args, args.inputs[i], *announced, true, report);
      }
    } catch (...) {
      fail(i, error_message(std::current_exception()));
      reports[i] = report.to_json(threads, errors[i]);
    }
  }
  // Concurrent inputs share the budget: fewer at a time until the largest ones fit together.
  std::size_t jobs = std::min<std::size_t>({args.jobs, n, static_cast<std::size_t>(threads)});
  if (args.budget && jobs > 1) {
    std::vector<std::uint64_t> sorted;
    for (std::size_t i = 0; i < n; ++i)
      if (errors[i].empty()) sorted.push_back(estimates[i]);
    std::sort(sorted.rbegin(), sorted.rend());
    auto top_sum = [&](std::size_t j) {
      std::uint64_t sum = 0;
      for (std::size_t t = 0; t < std::min(j, sorted.size()); ++t) sum += sorted[t];
      return sum;
    };
    while (jobs > 1 && top_sum(jobs) > args.budget) --jobs;
  }
  const bool sequential = jobs <= 1;
  auto run_input = [&](std::size_t i) {
    if (!errors[i].empty()) return;  // refused up front
    // Sequential inputs measure their own peak: the high-water mark is lowered to the current RSS.
    if (sequential) reset_peak_rss();
    RunReport report("reconstruct");
    const std::string label = "[" + std::to_string(i + 1) + "/" + std::to_string(n) + "] " + args.inputs[i];
    try {
      reconstruct_one(args, args.inputs[i], outputs[i], report, bar, i, label, args.shared.quiet, true);
    } catch (...) {
      fail(i, error_message(std::current_exception()));
    }
    reports[i] = report.to_json(threads, errors[i]);
  };
  run_with_exact_threads(threads, [&] {
    if (sequential) {
      for (std::size_t i = 0; i < n; ++i) run_input(i);
      return;
    }
    // Up to `jobs` inputs in flight, each pulling the next input; isolation keeps a thread that waits
    // inside one input's parallel loop from starting another input on its stack.
    std::atomic<std::size_t> next{0};
    tbb::task_group group;
    for (std::size_t w = 0; w < jobs; ++w)
      group.run([&] {
        for (std::size_t i; (i = next.fetch_add(1)) < n;) tbb::this_task_arena::isolate([&] { run_input(i); });
      });
    group.wait();
  });
  bar.clear();

  std::size_t failed = 0;
  std::uint64_t points = 0, triangles = 0;
  nlohmann::json failed_inputs = nlohmann::json::array(), stages = nlohmann::json::array();
  std::vector<std::string> stage_order;
  std::map<std::string, std::pair<double, std::uint64_t>> stage_sum;
  for (std::size_t i = 0; i < n; ++i) {
    if (!errors[i].empty()) {
      ++failed;
      failed_inputs.push_back(args.inputs[i]);
      continue;
    }
    points += reports[i].value("points", std::uint64_t{0});
    triangles += reports[i].value("triangles", std::uint64_t{0});
    for (const auto& s : reports[i]["stages"]) {
      const std::string name = s["name"].get<std::string>();
      if (!stage_sum.count(name)) stage_order.push_back(name);
      auto& acc = stage_sum[name];
      acc.first += s["seconds"].get<double>();
      acc.second = std::max(acc.second, s["peak_rss_bytes"].get<std::uint64_t>());
    }
  }
  for (const auto& name : stage_order)
    stages.push_back({{"name", name}, {"seconds", stage_sum[name].first}, {"peak_rss_bytes", stage_sum[name].second}});
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  // The whole job's peak: reset_peak_rss lowered VmHWM between inputs, so take the largest of theirs.
  std::uint64_t batch_peak = peak_rss_bytes();
  for (const auto& r : reports)
    if (r.is_object()) batch_peak = std::max(batch_peak, r.value("peak_rss_bytes", std::uint64_t{0}));
  nlohmann::json summary = {
      {"command", "reconstruct"},
      {"version", std::string(lfsrecon::version())},
      {"status", failed ? "error" : "ok"},
      {"batch", true},
      {"output_folder", folder},
      {"format", args.format},
      {"threads", threads},
      {"jobs", sequential ? std::size_t{1} : jobs},
      {"inputs", n},
      {"succeeded", n - failed},
      {"failed", failed},
      {"failed_inputs", failed_inputs},
      {"points", points},
      {"triangles", triangles},
      {"stages", stages},
      {"total_seconds", seconds},
      {"peak_rss_bytes", batch_peak},
      {"reports", reports},
  };
  if (failed) summary["error"] = std::to_string(failed) + " of " + std::to_string(n) + " inputs failed";
  if (args.budget) summary["max_memory_bytes"] = args.budget;
  int status = failed ? 1 : 0;
  try {
    write_report(args.shared, summary);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "lfsrecon: error: %s\n", e.what());
    status = 1;
  }
  if (!args.shared.quiet) {
    char line[160];
    std::snprintf(line, sizeof line, "reconstruct: %zu inputs, %zu done, %zu failed, %.2f s", n, n - failed, failed, seconds);
    bar.print_line(line);
  }
  return status;
}

}  // namespace

Subcommand register_reconstruct(CLI::App& app) {
  auto args = std::make_shared<ReconstructArgs>();
  CLI::App* sub = app.add_subcommand("reconstruct", "Reconstruct a triangle mesh (with its boundary) from a point cloud");
  sub->add_option("INPUT", args->inputs,
                  "Input point cloud(s) (.ply .xyz .txt .pts .pwn .off .obj); several: -o names a folder")
      ->required();
  sub->add_option("-o,--output", args->output,
                  "Output mesh (.ply .off .obj); a folder (created if missing) for several inputs, an existing folder or "
                  "a path ending in '/'")
      ->required();
  sub->add_option("-k", args->k, "Neighbours per point for kNN, tangent planes and cells")->check(CLI::Range(std::size_t{4}, std::size_t{96}));
  sub->add_option("--c", args->c, "Graph rule |st| <= c * max(phi(s), phi(t)); >= 2 keeps the local Delaunay edges")
      ->check(finite_in(1.0, 16.0));
  sub->add_option("--hops", args->hops, "Subsample sites are pairwise more than this many hops apart")->check(CLI::Range(1u, 16u));
  sub->add_option("--method", args->method, "kNN method: wspd or kdtree")->check(CLI::IsMember({"wspd", "kdtree"}));
  auto* format = sub->add_option("--format", args->format, "Mesh format of the files written into a folder: ply (default), off or obj")
                     ->check(CLI::IsMember({"ply", "off", "obj"}));
  auto* max_memory = sub->add_option("--max-memory", args->max_memory,
                  "Refuse, before any work, an input whose estimated peak memory exceeds BYTES (suffixes K M G T, binary)");
  sub->add_option("--jobs", args->jobs, "Folder mode: inputs reconstructed at the same time (default 1: one after another, each on all threads)")
      ->check(CLI::Range(1u, 256u));
  sub->add_flag("--progress", args->progress, "Progress on stderr even when it is not a terminal");
  add_shared_options(*sub, args->shared);
  return {sub, [args, format, max_memory] {
            return_large_blocks_to_the_system();
            if (max_memory->count() > 0) {
              const auto b = parse_byte_size(args->max_memory);
              if (!b) {
                std::fprintf(stderr, "lfsrecon: error: --max-memory '%s': expected a byte count such as 4G, 512M or 1000000\n",
                             args->max_memory.c_str());
                return 1;
              }
              args->budget = *b;
            }
            if (is_folder_target(*args)) return run_batch(*args);
            if (format->count() > 0 && lower_extension(args->output) != "." + args->format) {
              std::fprintf(stderr, "lfsrecon: error: --format %s contradicts the output '%s' (the extension chooses the format of a single output)\n",
                           args->format.c_str(), args->output.c_str());
              return 1;
            }
            return run_single(*args);
          }};
}

}  // namespace lfsrecon::cli
