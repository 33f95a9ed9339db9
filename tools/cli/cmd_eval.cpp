// lfsrecon eval MESH [--points INPUT] [--truth TRUTH.json | --reference REF_MESH] [--json]
// Topology of a triangle mesh (manifoldness, boundary loops, Euler characteristic, orientability,
// degenerate/duplicate faces), the share of input points used as vertices, and the geometric error
// both ways against the analytic surface of a truth file or a reference mesh, in units of the
// input's mean nearest-neighbour spacing. --json prints the evaluation as one JSON object.
// With --report -, stdout holds the report only; the summary or --json output goes to stderr.
#include <iostream>

#include "cli_common.hpp"
#include "lfsrecon/eval/evaluate.hpp"
#include "truth_file.hpp"

namespace lfsrecon::cli {
namespace {
struct EvalArgs {
  SharedOptions shared;
  std::string mesh, points, truth, reference;
  bool json = false;
};

void print_summary(std::ostream& out, const MeshEvaluation& e) {
  const MeshTopology& t = e.topology;
  out << "vertices " << t.vertices << ", faces " << t.faces << ", edges " << t.edges << "\n"
            << "euler characteristic " << t.euler_characteristic << ", components " << t.components
            << ", boundary loops " << t.boundary_loops << ", " << (t.orientable ? "orientable" : "non-orientable") << "\n"
            << "non-manifold edges " << t.non_manifold_edges << ", non-manifold vertices " << t.non_manifold_vertices
            << ", degenerate faces " << t.degenerate_faces << ", duplicate faces " << t.duplicate_faces << "\n";
  if (e.points_used) out << "points used " << *e.points_used << "\n";
  if (e.mesh_to_surface)
    out << "mesh -> surface (spacings): max " << e.mesh_to_surface->max << ", p99 " << e.mesh_to_surface->p99
              << ", mean " << e.mesh_to_surface->mean << "\n";
  if (e.surface_to_mesh)
    out << "surface -> mesh (spacings): max " << e.surface_to_mesh->max << ", p99 " << e.surface_to_mesh->p99
              << ", mean " << e.surface_to_mesh->mean << "\n";
}
}  // namespace

Subcommand register_eval(CLI::App& app) {
  auto args = std::make_shared<EvalArgs>();
  CLI::App* sub = app.add_subcommand("eval", "Evaluate a triangle mesh: topology, points used, error against a reference");
  sub->add_option("MESH", args->mesh, "Mesh to evaluate (.ply .off .obj)")->required();
  sub->add_option("--points", args->points, "The input point cloud (for points_used and the spacing unit)");
  auto* truth = sub->add_option("--truth", args->truth, "Truth JSON from 'lfsrecon sample --truth' (analytic reference)");
  auto* ref = sub->add_option("--reference", args->reference, "Reference mesh (.ply .off .obj)");
  truth->excludes(ref);
  sub->add_flag("--json", args->json, "Print the evaluation as JSON on stdout");
  add_shared_options(*sub, args->shared);
  return {sub, [args] {
            return run_command("eval", args->shared, [&](RunReport& report) {
              const TriangleMesh mesh = report.stage("read", [&] { return read_mesh(args->mesh); });
              ReadResult points;
              TriangleMesh reference;
              EvalOptions options;
              if (!args->points.empty()) {
                points = read_point_cloud(args->points);
                report.set_input_diagnostics(args->points, points);
                options.points = points.cloud.view();
              }
              if (!args->truth.empty()) options.shape = read_truth_shape(args->truth);
              if (!args->reference.empty()) {
                reference = read_mesh(args->reference);
                options.reference_mesh = &reference;
              }
              const MeshEvaluation e = report.stage("eval", [&] { return evaluate_mesh(mesh, options); });
              const std::string json = to_json(e);
              report.fields()["evaluation"] = nlohmann::json::parse(json);
              // With --report - stdout carries the report alone (it holds the evaluation too).
              std::ostream& os = args->shared.report_path == "-" ? std::cerr : std::cout;
              if (args->json)
                os << json << '\n';
              else if (!args->shared.quiet)
                print_summary(os, e);
            });
          }};
}

}  // namespace lfsrecon::cli
