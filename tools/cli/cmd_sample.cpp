// lfsrecon sample --shape NAME [--a A --b B --c C] --n N --sampling uniform|blue|adaptive
//                 [--noise F] [--outliers F] [--seed S] -o OUT.ply [--truth TRUTH.json] [--ascii]
// Writes the sample as PLY with per-vertex x y z, nx ny nz (true normals), lfs (true, Definition 2),
// r (true local sampling radius), boundary (uchar: within one spacing of the boundary) and outlier
// (uchar), and the surface facts as JSON (the truth file `lfsrecon eval --truth` reads).
#include <cmath>
#include <fstream>

#include "cli_common.hpp"
#include "lfsrecon/io/atomic_file.hpp"
#include "lfsrecon/sample/surface_sample.hpp"
#include "truth_file.hpp"

namespace lfsrecon::cli {
namespace {

struct SampleArgs {
  SharedOptions shared;
  std::string shape = "sphere", sampling = "blue", output, truth;
  double a = 0, b = 0, c = 0, noise = 0, outliers = 0;
  std::size_t n = 10000;
  std::uint64_t seed = 1;
  bool ascii = false, no_radius = false;
};

Sampling sampling_from_name(const std::string& s) {
  if (s == "uniform") return Sampling::uniform;
  if (s == "adaptive") return Sampling::adaptive;
  return Sampling::blue;
}

VertexProperty property(const std::string& name, PropertyType type, std::vector<double> values) {
  return VertexProperty{name, type, std::move(values)};
}

}  // namespace

Subcommand register_sample(CLI::App& app) {
  auto args = std::make_shared<SampleArgs>();
  CLI::App* sub = app.add_subcommand("sample", "Sample an analytic surface, with its ground truth");
  sub->add_option("--shape", args->shape,
                  "sphere | torus | ellipsoid | disk | annulus | hemisphere | cylinder | moebius | saddle")
      ->check(CLI::IsMember({"sphere", "torus", "ellipsoid", "disk", "annulus", "hemisphere", "cylinder", "moebius", "saddle"}));
  sub->add_option("--a", args->a, "Shape parameter a (see the README's table; 0 = default)");
  sub->add_option("--b", args->b, "Shape parameter b (0 = default)");
  sub->add_option("--c", args->c, "Shape parameter c (0 = default)");
  sub->add_option("--n", args->n, "Number of surface points")->check(CLI::Range(std::size_t{2}, std::size_t{1} << 31));
  sub->add_option("--sampling", args->sampling, "uniform (area-uniform random), blue (Poisson disk), adaptive (density ~ 1/lfs^2)")
      ->check(CLI::IsMember({"uniform", "blue", "adaptive"}));
  sub->add_option("--noise", args->noise, "Gaussian noise along the normal, sigma as a fraction of the spacing")->check(finite_in(0));
  sub->add_option("--outliers", args->outliers, "Uniform outliers in the bounding box, as a fraction of n")->check(finite_in(0));
  sub->add_option("--seed", args->seed, "Random seed (same seed, same bytes)");
  sub->add_option("-o,--output", args->output, "Output PLY file")->required();
  sub->add_option("--truth", args->truth, "Also write the surface facts as JSON to this file");
  sub->add_flag("--ascii", args->ascii, "Write ascii PLY instead of binary little endian");
  sub->add_flag("--no-sampling-radius", args->no_radius, "Skip the (costly) true local sampling radius r");
  add_shared_options(*sub, args->shared);
  return {sub, [args] {
            return run_command("sample", args->shared, [&](RunReport& report) {
              check_writable(args->output);
              if (!args->truth.empty()) check_writable(args->truth);
              ShapeParams shape{shape_from_name(args->shape), args->a, args->b, args->c};
              SampleOptions options;
              options.n = args->n;
              options.sampling = sampling_from_name(args->sampling);
              options.noise = args->noise;
              options.outliers = args->outliers;
              options.seed = args->seed;
              options.compute_sampling_radius = !args->no_radius;
              SurfaceSample s = report.stage("sample", [&] { return sample_surface(shape, options); });
              const std::size_t n = s.cloud.size();
              auto& props = s.cloud.properties;
              props.push_back(property("lfs", PropertyType::f64, s.lfs));
              if (!s.sampling_radius.empty()) props.push_back(property("r", PropertyType::f64, s.sampling_radius));
              props.push_back(property("boundary", PropertyType::u8, std::vector<double>(s.near_boundary.begin(), s.near_boundary.end())));
              props.push_back(property("outlier", PropertyType::u8, std::vector<double>(s.outlier.begin(), s.outlier.end())));
              report.stage("write", [&] {
                write_point_cloud_ply(args->output, s.cloud, args->ascii ? PlyEncoding::ascii : PlyEncoding::binary_little_endian);
                if (!args->truth.empty()) write_truth_file(args->truth, s, args->sampling, args->seed, args->noise, args->outliers);
              });
              report.set_points(n);
              report.fields()["shape"] = std::string(shape_name(s.shape.shape));
              report.fields()["spacing"] = s.spacing;
              info(args->shared, "sample: " + std::to_string(n) + " points of a " + std::string(shape_name(s.shape.shape)) +
                                     " (spacing " + std::to_string(s.spacing) + ") written to " + args->output);
            });
          }};
}

}  // namespace lfsrecon::cli
