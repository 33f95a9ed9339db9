// Analytic test surfaces with known geometry and topology: the ground truth every later stage is
// judged against. Each shape knows its closest-point map (for geometric error), its normal, its
// local feature size by Definition 2 of Scheffer & Vahrenhold (with boundary), and its topology.
// All functions are pure (thread-safe); each costs O(1) except where noted (the Möbius strip and
// the saddle use a small numeric search, a few microseconds per call). Formulas: lib/src/sample/TRUTH.md.
#pragma once
#include <Eigen/Core>
#include <string>
#include <string_view>

namespace lfsrecon {

enum class Shape { sphere, torus, ellipsoid, disk, annulus, hemisphere, cylinder, moebius, saddle };

/// Shape parameters. Meaning per shape (defaults in brackets are used when a value is <= 0):
///   sphere      a = radius [1]
///   torus       a = centre-line radius R [1], b = tube radius r [0.3]
///   ellipsoid   a, b, c = semi-axes along x, y, z [1, 0.7, 0.5]
///   disk        a = radius [1]                        (plane z = 0)
///   annulus     a = outer radius [1], b = inner radius [0.4]
///   hemisphere  a = radius [1]                        (z >= 0 half of the sphere)
///   cylinder    a = radius [0.5], b = height [1.5]    (open at both ends, axis z, z in [0, b])
///   moebius     a = centre-line radius [1], b = half-width [0.35]
///   saddle      a = radius of the patch in xy [1], c = curvature [0.5]: z = c (x^2 - y^2)
struct ShapeParams {
  Shape shape = Shape::sphere;
  double a = 0, b = 0, c = 0;
};

/// Fills defaults for non-positive parameters; throws Error(invalid_argument) for an impossible
/// shape (e.g. annulus inner >= outer, torus r >= R, moebius half-width >= radius).
ShapeParams normalized(ShapeParams p);

/// Parses "sphere", "torus", ... ; throws Error(invalid_argument) naming the accepted names.
Shape shape_from_name(std::string_view name);
std::string_view shape_name(Shape s);

struct SurfaceFacts {
  int euler_characteristic = 0;
  int boundary_loops = 0;
  int components = 1;
  bool orientable = true;
  double area = 0;
};

/// Topology and area (closed form, or converged quadrature for the ellipsoid and Möbius strip).
SurfaceFacts surface_facts(const ShapeParams& p);

/// The point of the surface (boundary included) nearest to x.
Eigen::Vector3d closest_point(const ShapeParams& p, const Eigen::Vector3d& x);

/// Unit normal of the surface at closest_point(p, x). Orientation: outward for closed surfaces,
/// hemisphere and cylinder; +z side for disk, annulus and saddle; for the (non-orientable) Möbius
/// strip the sign follows the parametrisation at the located parameter (treat it as unoriented).
Eigen::Vector3d surface_normal(const ShapeParams& p, const Eigen::Vector3d& x);

/// True for the shapes with a boundary (disk, annulus, hemisphere, cylinder, moebius, saddle).
bool has_boundary(Shape s);

/// Euclidean (3D, not geodesic) distance from x to the boundary curve(s); +inf for closed shapes.
double boundary_distance(const ShapeParams& p, const Eigen::Vector3d& x);

/// Axis-aligned bounding box of the surface (exact).
void bounding_box(const ShapeParams& p, Eigen::Vector3d& lo, Eigen::Vector3d& hi);

/// True when lfs has a closed form (all shapes except moebius and saddle).
bool has_analytic_lfs(Shape s);

/// Closed-form local feature size (Definition 2, see TRUTH.md) at the surface point nearest to x.
/// Throws Error(invalid_argument) when has_analytic_lfs(p.shape) is false (use LfsTruth).
double lfs_analytic(const ShapeParams& p, const Eigen::Vector3d& x);

}  // namespace lfsrecon
