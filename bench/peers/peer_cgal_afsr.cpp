// Peer: CGAL 5.5 Advancing Front Surface Reconstruction (Cohen-Steiner & Da, as packaged in
// libcgal-dev) on the same input as lfsrecon, for the peers table (tools/peers_table.sh).
// Parameters: AFSR's own scale-free defaults, radius_ratio_bound = 5 and beta = 0.52 (CGAL's user
// manual recommends them for all inputs), plus the manual's Perimeter priority functor with the
// bound expressed in the data's spacing: facets whose perimeter exceeds P * s are never added,
// where s = CGAL::compute_average_spacing(points, k = 6) (mean over points of the mean distance to
// their 6 nearest neighbours, CGAL's own estimate). P defaults to 0 = no bound (the manual's
// default); `--perimeter P` sets it.
// Threads: AFSR and its Delaunay triangulation are sequential, so threads = 1.
// Complexity: Delaunay triangulation of all points, O(n log n) expected, then the advancing front.
#include <CGAL/Advancing_front_surface_reconstruction.h>
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/compute_average_spacing.h>

#include <array>
#include <cmath>
#include <vector>

#include "peer_common.hpp"

namespace {

using Kernel = CGAL::Exact_predicates_inexact_constructions_kernel;
using Point = Kernel::Point_3;

// The manual's Perimeter functor: a candidate facet longer than `bound` in perimeter gets the
// "infinite" priority, i.e. is never used; otherwise AFSR's own priority (the smallest radius of a
// Delaunay sphere through the facet).
struct PerimeterBound {
  double bound = 0;
  template <typename AdvancingFront, typename CellHandle>
  double operator()(const AdvancingFront& adv, CellHandle& c, const int& index) const {
    if (bound == 0) return adv.smallest_radius_delaunay_sphere(c, index);
    const auto& p1 = c->vertex((index + 1) % 4)->point();
    const auto& p2 = c->vertex((index + 2) % 4)->point();
    const auto& p3 = c->vertex((index + 3) % 4)->point();
    const double d = std::sqrt(CGAL::squared_distance(p1, p2)) + std::sqrt(CGAL::squared_distance(p2, p3)) +
                     std::sqrt(CGAL::squared_distance(p3, p1));
    if (d > bound) return adv.infinity();
    return adv.smallest_radius_delaunay_sphere(c, index);
  }
};

double g_perimeter_spacings = 0;

}  // namespace

int main(int argc, char** argv) {
  // --perimeter is ours alone: strip it before the common parser sees the arguments.
  std::vector<char*> rest;
  for (int i = 0; i < argc; ++i) {
    if (std::string(argv[i]) == "--perimeter" && i + 1 < argc) {
      g_perimeter_spacings = std::atof(argv[++i]);
      continue;
    }
    rest.push_back(argv[i]);
  }
  return lfsrecon::peers::run_peer(
      static_cast<int>(rest.size()), rest.data(), "peer_cgal_afsr", "CGAL 5.5 Advancing Front Surface Reconstruction",
      [](const lfsrecon::PointCloud& cloud, const lfsrecon::peers::PeerArgs&) {
        using lfsrecon::peers::seconds_since;
        lfsrecon::peers::PeerResult r;
        auto t = std::chrono::steady_clock::now();
        std::vector<Point> points;
        points.reserve(cloud.size());
        for (std::size_t i = 0; i < cloud.size(); ++i)
          points.emplace_back(cloud.xyz[3 * i], cloud.xyz[3 * i + 1], cloud.xyz[3 * i + 2]);
        r.phases.emplace_back("convert", seconds_since(t));

        const double radius_ratio_bound = 5.0, beta = 0.52;
        double bound = 0, spacing = 0;
        if (g_perimeter_spacings > 0) {
          t = std::chrono::steady_clock::now();
          spacing = CGAL::compute_average_spacing<CGAL::Sequential_tag>(points, 6);
          bound = g_perimeter_spacings * spacing;
          r.phases.emplace_back("spacing", seconds_since(t));
        }
        t = std::chrono::steady_clock::now();
        std::vector<std::array<std::size_t, 3>> facets;
        CGAL::advancing_front_surface_reconstruction(points.begin(), points.end(), std::back_inserter(facets),
                                                     PerimeterBound{bound}, radius_ratio_bound, beta);
        r.phases.emplace_back("afsr", seconds_since(t));
        r.triangles.reserve(3 * facets.size());
        for (const auto& f : facets)
          for (std::size_t v : f) r.triangles.push_back(static_cast<lfsrecon::index_t>(v));
        r.threads = 1;
        r.parameters = {{"radius_ratio_bound", radius_ratio_bound},
                        {"beta", beta},
                        {"perimeter_spacings", g_perimeter_spacings},
                        {"average_spacing_k6", spacing},
                        {"perimeter_bound", bound}};
        return r;
      });
}
