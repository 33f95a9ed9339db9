// Peer: PCL 1.13 Greedy Projection Triangulation (Marton, Rusu & Beetz) with PCL's normal
// estimation, on the same input as lfsrecon, for the peers table (tools/peers_table.sh).
// Parameters, following PCL's "Fast triangulation of unordered point clouds" tutorial with its one
// absolute length replaced by a multiple of the data's spacing s = mean over points of the distance
// to the nearest other point (PCL's KdTreeFLANN, k = 2 counting the point itself):
//   normals: NormalEstimationOMP, k = 20 nearest neighbours (the tutorial's setKSearch(20));
//   GP3: mu = 2.5 (edge length <= mu * the local nearest-neighbour distance), search radius =
//   2 * mu * s (so that mu, the local and adaptive bound, is the one that acts on uniform data),
//   at most 100 neighbours, maximum surface angle 45 deg, triangle angles in [10, 120] deg, no normal
//   consistency assumed (the estimated normals are unoriented).
// Threads: the normal estimation uses OpenMP (all cores, or --threads N); GP3 is sequential.
// Complexity: kNN queries O(n log n), GP3 O(n * maxNN) plus its front bookkeeping.
#include <omp.h>
#include <pcl/common/io.h>
#include <pcl/features/normal_3d_omp.h>
#include <pcl/point_types.h>
#include <pcl/search/kdtree.h>
#include <pcl/surface/gp3.h>

#include <cmath>
#include <vector>

#include "peer_common.hpp"

int main(int argc, char** argv) {
  return lfsrecon::peers::run_peer(
      argc, argv, "peer_pcl_gp3", "PCL 1.13 GreedyProjectionTriangulation + NormalEstimationOMP",
      [](const lfsrecon::PointCloud& in, const lfsrecon::peers::PeerArgs& args) {
        using lfsrecon::peers::seconds_since;
        lfsrecon::peers::PeerResult r;
        const int threads = args.threads > 0 ? args.threads : omp_get_max_threads();
        auto t = std::chrono::steady_clock::now();
        pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
        cloud->resize(in.size());
        for (std::size_t i = 0; i < in.size(); ++i)
          (*cloud)[i] = pcl::PointXYZ(static_cast<float>(in.xyz[3 * i]), static_cast<float>(in.xyz[3 * i + 1]),
                                      static_cast<float>(in.xyz[3 * i + 2]));
        r.phases.emplace_back("convert", seconds_since(t));

        t = std::chrono::steady_clock::now();
        pcl::search::KdTree<pcl::PointXYZ>::Ptr tree(new pcl::search::KdTree<pcl::PointXYZ>);
        tree->setInputCloud(cloud);
        std::vector<double> d2(in.size(), -1.0);
        {
          pcl::Indices idx(2);
          std::vector<float> dist(2);
          for (std::size_t i = 0; i < in.size(); ++i)
            if (tree->nearestKSearch(static_cast<pcl::index_t>(i), 2, idx, dist) == 2) d2[i] = dist[1];
        }
        const double spacing = lfsrecon::peers::mean_from_squared(d2);
        r.phases.emplace_back("spacing", seconds_since(t));

        t = std::chrono::steady_clock::now();
        pcl::PointCloud<pcl::Normal>::Ptr normals(new pcl::PointCloud<pcl::Normal>);
        pcl::NormalEstimationOMP<pcl::PointXYZ, pcl::Normal> ne(static_cast<unsigned>(threads));
        ne.setInputCloud(cloud);
        ne.setSearchMethod(tree);
        ne.setKSearch(20);
        ne.compute(*normals);
        pcl::PointCloud<pcl::PointNormal>::Ptr with_normals(new pcl::PointCloud<pcl::PointNormal>);
        pcl::concatenateFields(*cloud, *normals, *with_normals);
        r.phases.emplace_back("normals", seconds_since(t));

        t = std::chrono::steady_clock::now();
        const double mu = 2.5, radius = 2 * mu * spacing;
        pcl::search::KdTree<pcl::PointNormal>::Ptr tree2(new pcl::search::KdTree<pcl::PointNormal>);
        tree2->setInputCloud(with_normals);
        pcl::GreedyProjectionTriangulation<pcl::PointNormal> gp3;
        gp3.setSearchRadius(radius);
        gp3.setMu(mu);
        gp3.setMaximumNearestNeighbors(100);
        gp3.setMaximumSurfaceAngle(M_PI / 4);
        gp3.setMinimumAngle(M_PI / 18);
        gp3.setMaximumAngle(2 * M_PI / 3);
        gp3.setNormalConsistency(false);
        gp3.setInputCloud(with_normals);
        gp3.setSearchMethod(tree2);
        std::vector<pcl::Vertices> polygons;
        gp3.reconstruct(polygons);
        r.phases.emplace_back("gp3", seconds_since(t));

        r.triangles.reserve(3 * polygons.size());
        for (const pcl::Vertices& p : polygons) {
          if (p.vertices.size() != 3) continue;
          for (auto v : p.vertices) r.triangles.push_back(static_cast<lfsrecon::index_t>(v));
        }
        r.threads = threads;
        r.parameters = {{"spacing_mean_nn", spacing},     {"normal_k", 20},
                        {"mu", mu},                        {"search_radius", radius},
                        {"search_radius_spacings", 2 * mu}, {"max_nearest_neighbors", 100},
                        {"max_surface_angle_deg", 45},     {"min_angle_deg", 10},
                        {"max_angle_deg", 120}};
        return r;
      });
}
