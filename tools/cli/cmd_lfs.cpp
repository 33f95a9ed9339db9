// lfsrecon lfs INPUT -o OUT.ply [-k K] [--no-boundary-guard] [--method wspd|kdtree]
// Writes the input points (file order) with per-vertex nx ny nz (float, PCA tangent-plane normal),
// phi (float, φ ≈ ε·lfs; NaN for degenerate points) and boundary (uchar 0/1). When the input had
// non-finite points (dropped), a uint32 property source_index gives each point's element index in
// the input file, so nothing is lost.
#include <cmath>

#include "cli_common.hpp"
#include "lfsrecon/lfs/estimate_lfs.hpp"

namespace lfsrecon::cli {
namespace {
struct LfsArgs {
  SharedOptions shared;
  std::string input, output, method = "wspd";
  std::size_t k = 16;
  bool no_guard = false, ascii = false;
};
}  // namespace

Subcommand register_lfs(CLI::App& app) {
  auto args = std::make_shared<LfsArgs>();
  CLI::App* sub = app.add_subcommand("lfs", "Estimate phi = eps * lfs per point (boundary-aware, Algorithm 2)");
  sub->add_option("INPUT", args->input, "Input point cloud (.ply .xyz .txt .pts .pwn .off .obj)")->required();
  sub->add_option("-o,--output", args->output, "Output PLY with nx ny nz phi boundary per point")->required();
  sub->add_option("-k", args->k, "Neighbours per point for the tangent plane and the cell")->check(CLI::Range(std::size_t{3}, std::size_t{96}));
  sub->add_flag("--no-boundary-guard", args->no_guard, "Do not restrict cells of boundary points by H_s (ablation)");
  sub->add_option("--method", args->method, "kNN method: wspd or kdtree")->check(CLI::IsMember({"wspd", "kdtree"}));
  sub->add_flag("--ascii", args->ascii, "Write ascii PLY instead of binary little endian");
  add_shared_options(*sub, args->shared);
  return {sub, [args] {
            return run_command("lfs", args->shared, [&](RunReport& report) {
              check_writable(args->output);
              ReadResult input = report.stage("read", [&] { return read_point_cloud(args->input); });
              report.set_input_diagnostics(args->input, input);
              KnnOptions knn_options;
              knn_options.k = args->k;
              knn_options.method = args->method == "kdtree" ? KnnMethod::kdtree : KnnMethod::wspd;
              const PointView view = input.cloud.view();
              const KnnResult knn = report.stage("knn", [&] { return all_knn(view, knn_options); });
              LfsOptions options;
              options.boundary_guard = !args->no_guard;
              const LfsResult lfs = report.stage("lfs", [&] { return estimate_lfs(view, knn, options); });

              PointCloud out;
              const std::size_t n = input.cloud.size();
              out.xyz = std::move(input.cloud.xyz);
              out.normals = lfs.normals;
              out.properties.push_back({"phi", PropertyType::f32, lfs.phi});
              out.properties.push_back({"boundary", PropertyType::u8, std::vector<double>(lfs.is_boundary.begin(), lfs.is_boundary.end())});
              if (!input.non_finite.empty())
                out.properties.push_back({"source_index", PropertyType::u32, std::vector<double>(input.source_index.begin(), input.source_index.end())});
              report.stage("write", [&] {
                write_point_cloud_ply(args->output, out, args->ascii ? PlyEncoding::ascii : PlyEncoding::binary_little_endian);
              });
              const LfsDiagnostics& d = lfs.diagnostics;
              report.fields()["k"] = args->k;
              report.fields()["boundary_guard"] = !args->no_guard;
              report.fields()["diagnostics"] = {
                  {"ok", d.ok}, {"cut_by_hs", d.cut_by_hs}, {"degenerate", d.degenerate}, {"boundary", d.boundary},
                  {"failed_lemma5", d.failed_lemma5}, {"unbounded", d.unbounded}, {"unbounded_after_hs", d.unbounded_after_hs},
                  {"uncertified", d.uncertified}, {"pca_fallback", d.pca_fallback}, {"invalid_clips", d.invalid_clips},
                  {"second_layer_clamped", d.second_layer_clamped}, {"second_layer_dropped", d.second_layer_dropped}};
              double sum = 0;
              std::size_t finite = 0;
              for (double p : lfs.phi)
                if (std::isfinite(p)) { sum += p; ++finite; }
              report.fields()["mean_phi"] = finite ? sum / static_cast<double>(finite) : 0.0;
              info(args->shared, "lfs: " + std::to_string(n) + " points, " + std::to_string(d.boundary) + " on the boundary, " +
                                     std::to_string(d.degenerate) + " degenerate, mean phi " +
                                     std::to_string(finite ? sum / static_cast<double>(finite) : 0.0) + ", written to " + args->output);
            });
          }};
}

}  // namespace lfsrecon::cli
