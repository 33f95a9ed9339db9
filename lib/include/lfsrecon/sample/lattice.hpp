// Lattice fixtures with an exactly known local sampling radius r(s) (for the phi tests of the
// paper's section 8 experiment): hexagonal (spacing h, r = h / sqrt(3)) and square (r = h / sqrt(2))
// lattices on a flat disk, and a hexagonal lattice wrapped onto an open cylinder (m points per ring,
// circumference m h, rows h sqrt(3)/2 apart, alternate rows turned by half a step) whose restricted
// Voronoi cells (3D distances) have r = (4 a^2 sin^2(pi / (2 m)) + 3 h^2 / 4) / (sqrt(3) h),
// a = m h / (2 pi) (all six cell vertices are equidistant; -> h / sqrt(3) as m grows). The exact r
// holds for points flagged `interior` (all lattice neighbours present and the cell on the surface).
// Pure, O(number of points), thread-safe.
#pragma once
#include <cstdint>
#include <vector>

#include "lfsrecon/core/point_cloud.hpp"
#include "lfsrecon/sample/surface.hpp"

namespace lfsrecon {

enum class LatticeKind { hexagonal, square };

struct LatticeFixture {
  ShapeParams shape;                   ///< normalized disk or cylinder the points lie on
  PointCloud cloud;                    ///< xyz + true normals
  std::vector<std::uint8_t> interior;  ///< 1 where r(s) == exact_r exactly
  double h = 0;                        ///< lattice spacing (nearest-neighbour distance)
  double exact_r = 0;                  ///< r(s) of the interior points
};

/// Lattice points (one at the centre) within a disk of radius `disk_radius` in the plane z = 0.
/// Throws Error(invalid_argument) unless 0 < h < disk_radius / 2.
LatticeFixture lattice_on_disk(LatticeKind kind, double h, double disk_radius);

/// Hexagonal lattice on the cylinder of radius m h / (2 pi); `rows` rings, the first and last at
/// distance h from the cylinder's ends. Throws Error(invalid_argument) unless h > 0, m >= 12, rows >= 3.
LatticeFixture hex_lattice_on_cylinder(double h, int ring_points, int rows);

/// r for the cylinder lattice (formula above).
double cylinder_lattice_radius(double h, int ring_points);

}  // namespace lfsrecon
