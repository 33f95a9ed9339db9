// Point samples of the analytic test surfaces with per-point ground truth (normal, lfs by
// Definition 2, near-boundary flag, local sampling radius), and the sampling-radius estimator.
// Samplers: area-uniform random (exact area measure), blue noise (Poisson-disk dart throwing from a
// dense area-uniform candidate set) and adaptive (Poisson-disk with radius proportional to lfs:
// density ~ 1/lfs^2, i.e. roughly constant epsilon). Randomness is our own splitmix64/xoshiro256**
// with per-point streams: the same options give the same bytes on every platform and for any thread
// count. Measured CPU time (sum over threads; wall is about half on 2 idle cores): 1e6 uniform
// sphere points with normals, lfs, spacing, no sampling radius 3 s (saddle, numeric lfs: 14 s);
// 50k blue-noise torus points with full truth including r(s) 6 s (Möbius strip 8.5 s). Thread-safe.
#pragma once
#include <cstdint>
#include <vector>

#include "lfsrecon/core/point_cloud.hpp"
#include "lfsrecon/core/point_view.hpp"
#include "lfsrecon/sample/lfs_truth.hpp"
#include "lfsrecon/sample/surface.hpp"

namespace lfsrecon {

enum class Sampling { uniform, blue, adaptive };

struct SampleOptions {
  std::size_t n = 10000;                ///< surface samples (outliers come on top)
  Sampling sampling = Sampling::uniform;
  double noise = 0;     ///< Gaussian displacement along the true normal, sigma = noise * spacing
  double outliers = 0;  ///< round(outliers * n) extra points uniform in the bounding box (padded by 10%)
  std::uint64_t seed = 1;
  bool compute_sampling_radius = true;
  int sampling_radius_density = 48;     ///< dense surface points per sample for r(s)
  int blue_candidates = 16;             ///< area-uniform candidates per target point (blue, adaptive)
  LfsTruthOptions lfs{};                ///< resolution of the numeric lfs (Möbius strip, saddle)
};

struct SurfaceSample {
  PointCloud cloud;                    ///< xyz (noisy if noise > 0) + true normals (float; outliers: 0)
  std::vector<double> lfs;             ///< lfs of the clean surface point (outliers: NaN)
  std::vector<double> sampling_radius; ///< r(s) of the clean sample (outliers: NaN; empty if not computed)
  std::vector<std::uint8_t> near_boundary;  ///< Euclidean distance of the clean point to the boundary < spacing
  std::vector<std::uint8_t> outlier;        ///< 1 for the appended outliers
  double spacing = 0;        ///< mean nearest-neighbour distance of the clean surface samples
  double poisson_radius = 0; ///< blue: minimum distance between samples; adaptive: k with r(x) = k lfs(x)
  SurfaceFacts facts;
  ShapeParams shape;         ///< normalized parameters
};

/// Throws Error(invalid_argument) for n < 2, negative noise/outliers, or bad shape parameters.
/// The blue/adaptive samplers return exactly n surface points: the radius is tuned so that dart
/// throwing accepts at least n candidates and the last accepted excess (< 2%) is dropped. On the
/// shapes with boundary the sample also covers the boundary curves: every boundary point lies
/// within the radius (+ 1/64 of it) of a sample, through darts on the curves where the random
/// ones left a gap (the random darts are cut so that the total stays n).
SurfaceSample sample_surface(const ShapeParams& shape, const SampleOptions& options);

struct SamplingRadiusOptions {
  int density = 48;        ///< dense surface points per sample
  std::uint64_t seed = 0x7261646975735f31ULL;
  bool refine = true;      ///< refine the furthest dense point to the exact cell vertex (Newton / bisection)
};

/// The local sampling radius r(s) = max distance from s to a point of the surface whose nearest
/// sample is s (circumradius of the restricted Voronoi cell on the surface, 3D distances), for
/// samples lying on the surface. Dense estimate (density * n area-uniform points plus a dense
/// boundary polyline) with per-sample refinement: candidate restricted Voronoi vertices of s with
/// pairs of its neighbours (cell adjacency seen by the dense points plus the 16 nearest samples,
/// widened to 48 / 96 when the cell is large) are solved by Newton on the shape's parametrisation
/// and accepted only if verified to be vertices of s's cell; for boundary cells the furthest
/// boundary point is moved to where the cell's boundary arc ends (bisection). Never larger than the
/// true value up to rounding; exact to 1e-9 on lattices (tested). Deterministic, parallel.
std::vector<double> sampling_radius(const ShapeParams& shape, const PointView& samples, const SamplingRadiusOptions& options = {});

/// Mean nearest-neighbour distance (0 for fewer than 2 points).
double mean_spacing(const PointView& points);

}  // namespace lfsrecon
