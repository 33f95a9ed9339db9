// Peer: Open3D 0.16 Ball Pivoting (Bernardini et al.) with Open3D's normal estimation and
// orientation, on the same input as lfsrecon, for the peers table (tools/peers_table.sh).
// Parameters from the data's spacing s = mean of PointCloud::ComputeNearestNeighborDistance()
// (mean over points of the distance to the nearest other point), as Open3D's documentation and
// tutorials derive them:
//   normals: EstimateNormals(KDTreeSearchParamHybrid(radius = 4 s, max_nn = 30)) (the tutorial's
//   hybrid search, its absolute radius replaced by 4 s), then OrientNormalsConsistentTangentPlane(k =
//   16), because ball pivoting rejects triangles whose vertex normals disagree in sign (without it,
//   `--no-orient`, a 1e4-point hemisphere comes out in 22 pieces with 32 holes);
//   BPA radii {s, 2 s, 4 s} (the tutorial's doubling list, starting at the spacing).
// Threads: the kNN distances and the normals use OpenMP (all cores, or --threads N); the
// orientation (a spanning tree over a Qhull Delaunay tetrahedralization) and BPA are sequential.
// The orientation dominates: about 95 of 100 s on a 1e5-point torus, and on the 1e5-point hemisphere
// it does not finish within 10 minutes (the process sits in Qhull's qh_addpoint/qh_resetlists).
// Complexity: kNN O(n log n), orientation O(n k log n), BPA O(n) ball pivots per radius.
#include <omp.h>
#include <open3d/geometry/KDTreeSearchParam.h>
#include <open3d/geometry/PointCloud.h>
#include <open3d/geometry/TriangleMesh.h>
#include <open3d/utility/Logging.h>

#include <cmath>
#include <memory>
#include <vector>

#include "peer_common.hpp"

namespace {
bool g_orient = true;
}

int main(int argc, char** argv) {
  open3d::utility::SetVerbosityLevel(open3d::utility::VerbosityLevel::Error);
  // --no-orient is ours alone: strip it before the common parser sees the arguments.
  std::vector<char*> rest;
  for (int i = 0; i < argc; ++i) {
    if (std::string(argv[i]) == "--no-orient") {
      g_orient = false;
      continue;
    }
    rest.push_back(argv[i]);
  }
  return lfsrecon::peers::run_peer(
      static_cast<int>(rest.size()), rest.data(), "peer_open3d_bpa", "Open3D 0.16 CreateFromPointCloudBallPivoting + EstimateNormals",
      [](const lfsrecon::PointCloud& in, const lfsrecon::peers::PeerArgs& args) {
        using lfsrecon::peers::seconds_since;
        lfsrecon::peers::PeerResult r;
        const int threads = args.threads > 0 ? args.threads : omp_get_max_threads();
        omp_set_num_threads(threads);
        auto t = std::chrono::steady_clock::now();
        open3d::geometry::PointCloud pcd;
        pcd.points_.resize(in.size());
        for (std::size_t i = 0; i < in.size(); ++i)
          pcd.points_[i] = Eigen::Vector3d(in.xyz[3 * i], in.xyz[3 * i + 1], in.xyz[3 * i + 2]);
        r.phases.emplace_back("convert", seconds_since(t));

        t = std::chrono::steady_clock::now();
        const std::vector<double> nn = pcd.ComputeNearestNeighborDistance();
        double sum = 0;
        for (double d : nn) sum += d;
        const double spacing = nn.empty() ? 0.0 : sum / static_cast<double>(nn.size());
        r.phases.emplace_back("spacing", seconds_since(t));

        t = std::chrono::steady_clock::now();
        const double normal_radius = 4 * spacing;
        const int normal_max_nn = 30, orient_k = 16;
        pcd.EstimateNormals(open3d::geometry::KDTreeSearchParamHybrid(normal_radius, normal_max_nn));
        r.phases.emplace_back("normals", seconds_since(t));
        if (g_orient) {
          t = std::chrono::steady_clock::now();
          pcd.OrientNormalsConsistentTangentPlane(static_cast<std::size_t>(orient_k));
          r.phases.emplace_back("orient", seconds_since(t));
        }

        t = std::chrono::steady_clock::now();
        const std::vector<double> radii = {spacing, 2 * spacing, 4 * spacing};
        std::shared_ptr<open3d::geometry::TriangleMesh> mesh =
            open3d::geometry::TriangleMesh::CreateFromPointCloudBallPivoting(pcd, radii);
        r.phases.emplace_back("bpa", seconds_since(t));

        // BPA's vertices are the cloud's points in order; check rather than assume.
        if (mesh->vertices_.size() != in.size())
          throw std::runtime_error("Open3D BPA returned " + std::to_string(mesh->vertices_.size()) +
                                   " vertices for " + std::to_string(in.size()) + " points");
        r.triangles.reserve(3 * mesh->triangles_.size());
        for (const Eigen::Vector3i& f : mesh->triangles_)
          for (int c = 0; c < 3; ++c) r.triangles.push_back(static_cast<lfsrecon::index_t>(f[c]));
        r.threads = threads;
        r.parameters = {{"spacing_mean_nn", spacing},    {"normal_radius", normal_radius},
                        {"normal_max_nn", normal_max_nn}, {"orient_k", g_orient ? orient_k : 0},
                        {"radius_1", radii[0]},           {"radius_2", radii[1]},
                        {"radius_3", radii[2]}};
        return r;
      });
}
