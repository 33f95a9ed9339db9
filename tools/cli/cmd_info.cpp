// lfsrecon info INPUT: what a point file holds (points, dropped non-finite elements, bounding box,
// normals, extra properties) without running any stage, on stdout (on stderr with --report -).
#include <algorithm>
#include <cmath>
#include <iostream>
#include <limits>

#include "cli_common.hpp"

namespace lfsrecon::cli {
namespace {
struct InfoArgs {
  SharedOptions shared;
  std::string input;
};
}  // namespace

Subcommand register_info(CLI::App& app) {
  auto args = std::make_shared<InfoArgs>();
  CLI::App* sub = app.add_subcommand("info", "Describe a point cloud file (points, bounding box, properties)");
  sub->add_option("INPUT", args->input, "Input point cloud (.ply .xyz .txt .pts .pwn .off .obj)")->required();
  add_shared_options(*sub, args->shared);
  return {sub, [args] {
            return run_command("info", args->shared, [&](RunReport& report) {
              const ReadResult input = report.stage("read", [&] { return read_point_cloud(args->input); });
              report.set_input_diagnostics(args->input, input);
              const PointCloud& c = input.cloud;
              double lo[3], hi[3];
              for (int d = 0; d < 3; ++d) {
                lo[d] = std::numeric_limits<double>::infinity();
                hi[d] = -lo[d];
              }
              for (std::size_t i = 0; i < c.size(); ++i)
                for (int d = 0; d < 3; ++d) {
                  lo[d] = std::min(lo[d], c.xyz[3 * i + static_cast<std::size_t>(d)]);
                  hi[d] = std::max(hi[d], c.xyz[3 * i + static_cast<std::size_t>(d)]);
                }
              nlohmann::json props = nlohmann::json::array();
              for (const auto& p : c.properties) props.push_back(p.name);
              auto& f = report.fields();
              f["has_normals"] = c.has_normals();
              f["properties"] = props;
              if (!c.xyz.empty()) {
                f["bbox_min"] = {lo[0], lo[1], lo[2]};
                f["bbox_max"] = {hi[0], hi[1], hi[2]};
              }
              // With --report - stdout carries the report alone; the description then goes to stderr.
              std::ostream& os = args->shared.report_path == "-" ? std::cerr : std::cout;
              if (!args->shared.quiet) {
                os << args->input << ": " << c.size() << " points";
                if (!input.non_finite.empty()) os << " (" << input.non_finite.size() << " non-finite dropped)";
                os << (c.has_normals() ? ", normals" : "") << '\n';
                if (!c.xyz.empty())
                  os << "bbox: [" << lo[0] << ", " << lo[1] << ", " << lo[2] << "] - [" << hi[0] << ", " << hi[1]
                            << ", " << hi[2] << "]\n";
                for (const auto& p : c.properties) os << "property: " << p.name << '\n';
              }
            });
          }};
}

}  // namespace lfsrecon::cli
