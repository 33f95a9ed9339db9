// lfsrecon reconstruct INPUT -o OUT.(ply|off|obj) [-k K] [--c C] [--hops H]
// The whole pipeline: a triangle mesh whose vertices are the input points (file order; points
// dropped for non-finite coordinates are not in the file's vertex list) and whose boundary loops are
// the surface's. The report carries per-stage times, counts and every stage's diagnostics.
#include <unistd.h>

#include <cmath>
#include <cstdio>

#include "cli_common.hpp"
#include "lfsrecon/mesh/reconstruct.hpp"

namespace lfsrecon::cli {
namespace {
struct ReconstructArgs {
  SharedOptions shared;
  std::string input, output, method = "wspd";
  std::size_t k = 16;
  double c = 2.5;
  unsigned hops = 3;
  bool progress = false;
};

nlohmann::json diagnostics_json(const Reconstruction& r) {
  const ReconstructDiagnostics& d = r.diagnostics;
  return {
      {"points", d.points},
      {"non_finite", d.non_finite},
      {"degenerate", d.degenerate},
      {"unused_points", d.unused},
      {"excluded_points", r.excluded.size()},
      {"sites", d.sites},
      {"site_triangles", d.site_triangles},
      {"lfs", {{"boundary", d.lfs.boundary}, {"cut_by_hs", d.lfs.cut_by_hs}, {"degenerate", d.lfs.degenerate},
               {"uncertified", d.lfs.uncertified}}},
      {"graph", {{"edges", d.graph.edges}, {"mean_degree", d.graph.mean_degree}, {"max_degree", d.graph.max_degree},
                 {"isolated", d.graph.isolated}}},
      {"subsample", {{"sites", d.subsample.sites}, {"rounds", d.subsample.rounds}}},
      {"voronoi", {{"max_hop", d.voronoi.max_hop}, {"unreachable", d.voronoi.unreachable}}},
      {"adjacency", {{"certified_pairs", d.adjacency.certified_pairs}, {"max_degree", d.adjacency.max_degree}}},
      {"faces", {{"consensus_triangles", d.faces.consensus_triangles}, {"holes_filled", d.faces.holes_filled},
                 {"holes_not_filled", d.faces.holes_not_filled}, {"pinch_triangles_removed", d.faces.pinch_triangles_removed},
                 {"components", d.faces.components}, {"non_orientable_components", d.faces.non_orientable_components}}},
      {"reinsert", {{"inserted", d.reinsert.inserted}, {"boundary_attachments", d.reinsert.boundary_attachments},
                    {"duplicates", d.reinsert.duplicates}, {"locate_failures", d.reinsert.locate_failures},
                    {"flips", d.reinsert.flips}}},
  };
}
}  // namespace

Subcommand register_reconstruct(CLI::App& app) {
  auto args = std::make_shared<ReconstructArgs>();
  CLI::App* sub = app.add_subcommand("reconstruct", "Reconstruct a triangle mesh (with its boundary) from a point cloud");
  sub->add_option("INPUT", args->input, "Input point cloud (.ply .xyz .txt .pts .off .obj)")->required();
  sub->add_option("-o,--output", args->output, "Output mesh (.ply .off .obj)")->required();
  sub->add_option("-k", args->k, "Neighbours per point for kNN, tangent planes and cells")->check(CLI::Range(std::size_t{4}, std::size_t{96}));
  sub->add_option("--c", args->c, "Graph rule |st| <= c * max(phi(s), phi(t)); >= 2 keeps the local Delaunay edges")
      ->check(CLI::Range(1.0, 16.0));
  sub->add_option("--hops", args->hops, "Subsample sites are pairwise more than this many hops apart")->check(CLI::Range(1u, 16u));
  sub->add_option("--method", args->method, "kNN method: wspd or kdtree")->check(CLI::IsMember({"wspd", "kdtree"}));
  sub->add_flag("--progress", args->progress, "Progress on stderr even when it is not a terminal");
  add_shared_options(*sub, args->shared);
  return {sub, [args] {
            return run_command("reconstruct", args->shared, [&](RunReport& report) {
              check_writable(args->output);
              ReadResult input = report.stage("read", [&] { return read_point_cloud(args->input); });
              report.set_input_diagnostics(args->input, input);
              ReconstructOptions options;
              options.knn.k = args->k;
              options.knn.method = args->method == "kdtree" ? KnnMethod::kdtree : KnnMethod::wspd;
              options.graph.c = args->c;
              options.hops = args->hops;
              const bool show = !args->shared.quiet && (args->progress || isatty(STDERR_FILENO));
              if (show)
                options.progress = [](std::string_view stage, double fraction) {
                  std::fprintf(stderr, "\r%-10.*s %5.1f%%", static_cast<int>(stage.size()), stage.data(), 100.0 * fraction);
                  std::fflush(stderr);
                  return true;
                };
              const Reconstruction r = reconstruct(input.cloud.view(), options);
              if (show) std::fprintf(stderr, "\n");
              for (const StageTime& s : r.stages) report.add_stage(s.name, s.seconds);
              report.stage("write", [&] { write_mesh(args->output, r.mesh); });
              auto& f = report.fields();
              f["k"] = args->k;
              f["c"] = args->c;
              f["hops"] = args->hops;
              f["triangles"] = r.mesh.triangle_count();
              f["boundary_loops"] = r.boundary_loops.size();
              f["orientable"] = r.orientable;
              f["diagnostics"] = diagnostics_json(r);
              info(args->shared, "reconstruct: " + std::to_string(input.cloud.size()) + " points -> " +
                                     std::to_string(r.mesh.triangle_count()) + " triangles, " +
                                     std::to_string(r.boundary_loops.size()) + " boundary loops, " +
                                     (r.orientable ? "orientable" : "non-orientable") + ", written to " + args->output);
            });
          }};
}

}  // namespace lfsrecon::cli
