// Lattice fixtures with exact sampling radius (contract and formulas in lattice.hpp). O(points).
#include "lfsrecon/sample/lattice.hpp"

#include <cmath>

#include "lfsrecon/core/error.hpp"
#include "sample_detail.hpp"

namespace lfsrecon {
using namespace detail::sample;

LatticeFixture lattice_on_disk(LatticeKind kind, double h, double R) {
  if (!(h > 0) || !(R > 2 * h) || !std::isfinite(R)) throw Error(ErrorCode::invalid_argument, "lattice_on_disk: need 0 < h < disk_radius / 2");
  LatticeFixture f;
  f.shape = normalized({Shape::disk, R, 0, 0});
  f.h = h;
  const bool hex = kind == LatticeKind::hexagonal;
  f.exact_r = hex ? h / std::sqrt(3.0) : h / std::sqrt(2.0);
  const double dy = hex ? h * std::sqrt(3.0) / 2 : h;
  const int nj = static_cast<int>(std::ceil(R / dy)) + 1, ni = static_cast<int>(std::ceil(R / h)) + 2;
  for (int j = -nj; j <= nj; ++j)
    for (int i = -ni; i <= ni; ++i) {
      const double x = h * i + (hex && (j & 1) ? 0.5 * h : 0.0), y = dy * j;
      const double rho = std::hypot(x, y);
      if (rho > R) continue;
      f.cloud.xyz.insert(f.cloud.xyz.end(), {x, y, 0.0});
      f.cloud.normals.insert(f.cloud.normals.end(), {0.0f, 0.0f, 1.0f});
      // all neighbours within distance h exist and the cell (radius <= h / sqrt 2) lies in the disk
      f.interior.push_back(rho + h <= R * (1 - 1e-12));
    }
  return f;
}

double cylinder_lattice_radius(double h, int m) {
  const double a = m * h / (2 * pi), c = 2 * a * std::sin(pi / (2.0 * m));
  return (c * c + 0.75 * h * h) / (std::sqrt(3.0) * h);
}

LatticeFixture hex_lattice_on_cylinder(double h, int m, int rows) {
  if (!(h > 0) || !std::isfinite(h) || m < 12 || rows < 3)
    throw Error(ErrorCode::invalid_argument, "hex_lattice_on_cylinder: need h > 0, ring_points >= 12, rows >= 3");
  LatticeFixture f;
  const double a = m * h / (2 * pi), dz = h * std::sqrt(3.0) / 2;
  f.shape = normalized({Shape::cylinder, a, 2 * h + (rows - 1) * dz, 0});
  f.h = h;
  f.exact_r = cylinder_lattice_radius(h, m);
  for (int k = 0; k < rows; ++k)
    for (int j = 0; j < m; ++j) {
      const double th = 2 * pi * (j + 0.5 * (k & 1)) / m;
      f.cloud.xyz.insert(f.cloud.xyz.end(), {a * std::cos(th), a * std::sin(th), h + k * dz});
      f.cloud.normals.insert(f.cloud.normals.end(), {static_cast<float>(std::cos(th)), static_cast<float>(std::sin(th)), 0.0f});
      f.interior.push_back(k > 0 && k + 1 < rows);
    }
  return f;
}

}  // namespace lfsrecon
