// Reference triangulations of the analytic surfaces (contract in surface_mesh.hpp). Each shape is a
// parameter grid: vertex ids are assigned once per distinct surface point (poles, centres and seams
// are shared), quads are split along one diagonal, and every triangle is oriented so that its
// geometric normal agrees with the chart normal at its parameter centroid. O(resolution^2).
#include "lfsrecon/sample/surface_mesh.hpp"

#include <cmath>
#include <functional>

#include "lfsrecon/core/error.hpp"
#include "sample_detail.hpp"

namespace lfsrecon {
using namespace detail::sample;

namespace {

struct Builder {
  const ShapeParams& p;
  TriangleMesh mesh;
  std::vector<double> pu, pv;  // parameters of each vertex (one representative)

  index_t vertex(double u, double v) {
    const Chart ch = chart(p, u, v);
    for (int d = 0; d < 3; ++d) mesh.vertices.push_back(ch.x[d]);
    pu.push_back(u);
    pv.push_back(v);
    return static_cast<index_t>(pu.size() - 1);
  }
  // (a, b, c) with their parameters in one consistent local chart (seams pass explicit values).
  void tri(index_t a, index_t b, index_t c, double ua, double va, double ub, double vb, double uc, double vc) {
    if (a == b || b == c || a == c) return;
    const Chart ch = chart(p, (ua + ub + uc) / 3, (va + vb + vc) / 3);
    auto X = [&](index_t i) { return Eigen::Vector3d(mesh.vertices[3 * i], mesh.vertices[3 * i + 1], mesh.vertices[3 * i + 2]); };
    const Eigen::Vector3d g = (X(b) - X(a)).cross(X(c) - X(a));
    if (g.dot(ch.n) < 0) std::swap(b, c);
    mesh.triangles.insert(mesh.triangles.end(), {a, b, c});
  }
};

int steps_for(double length, double step) { return std::max(3, static_cast<int>(std::lround(length / step))); }

}  // namespace

TriangleMesh triangulate_surface(const ShapeParams& shape, int res) {
  if (res < 3 || res > 20000) throw Error(ErrorCode::invalid_argument, "triangulate_surface: resolution must be in [3, 20000]");
  const ShapeParams p = normalized(shape);
  Builder b{p, {}, {}, {}};
  const int N = res;
  // Generic ring grid: rows i = 0..nr-1 at u_i, each with nv vertices at v_j = 2 pi j / nv (periodic).
  // Optional single vertices at u_first / u_last (poles, centres) close the grid.
  auto rings = [&](const std::vector<double>& us, int nv, bool pole_first, double u_pole_first, bool pole_last,
                   double u_pole_last, bool periodic_u) {
    const int nr = static_cast<int>(us.size());
    std::vector<index_t> id(static_cast<std::size_t>(nr) * nv);
    for (int i = 0; i < nr; ++i)
      for (int j = 0; j < nv; ++j) id[i * nv + j] = b.vertex(us[i], 2 * pi * j / nv);
    auto V = [&](int i, int j) { return id[static_cast<std::size_t>(i) * nv + ((j % nv) + nv) % nv]; };
    const int rows = periodic_u ? nr : nr - 1;
    for (int i = 0; i < rows; ++i) {
      const int i2 = (i + 1) % nr;
      const double u1 = us[i], u2 = periodic_u && i2 == 0 ? us[0] + 2 * pi : us[i2];
      for (int j = 0; j < nv; ++j) {
        const double v1 = 2 * pi * j / nv, v2 = 2 * pi * (j + 1) / nv;
        b.tri(V(i, j), V(i2, j), V(i2, j + 1), u1, v1, u2, v1, u2, v2);
        b.tri(V(i, j), V(i2, j + 1), V(i, j + 1), u1, v1, u2, v2, u1, v2);
      }
    }
    if (pole_first) {
      const index_t c = b.vertex(u_pole_first, 0);
      for (int j = 0; j < nv; ++j) {
        const double v1 = 2 * pi * j / nv, v2 = 2 * pi * (j + 1) / nv;
        b.tri(c, V(0, j), V(0, j + 1), u_pole_first, 0.5 * (v1 + v2), us[0], v1, us[0], v2);
      }
    }
    if (pole_last) {
      const index_t c = b.vertex(u_pole_last, 0);
      for (int j = 0; j < nv; ++j) {
        const double v1 = 2 * pi * j / nv, v2 = 2 * pi * (j + 1) / nv;
        b.tri(c, V(nr - 1, j + 1), V(nr - 1, j), u_pole_last, 0.5 * (v1 + v2), us[nr - 1], v2, us[nr - 1], v1);
      }
    }
  };
  auto lin = [](double a, double c, int n, int from, int to) {
    std::vector<double> v;
    for (int i = from; i <= to; ++i) v.push_back(a + (c - a) * i / n);
    return v;
  };
  switch (p.shape) {
    case Shape::sphere: case Shape::ellipsoid: rings(lin(0, pi, N, 1, N - 1), 2 * N, true, 0, true, pi, false); break;
    case Shape::hemisphere: rings(lin(0, 0.5 * pi, N, 1, N), 4 * N, true, 0, false, 0, false); break;
    case Shape::disk: rings(lin(0, p.a, N, 1, N), std::max(8, 4 * N), true, 0, false, 0, false); break;
    case Shape::saddle: rings(lin(0, p.a, N, 1, N), std::max(8, 4 * N), true, 0, false, 0, false); break;
    case Shape::annulus: rings(lin(p.b, p.a, N, 0, N), steps_for(2 * pi * p.a, (p.a - p.b) / N), false, 0, false, 0, false); break;
    case Shape::cylinder: rings(lin(0, p.b, N, 0, N), steps_for(2 * pi * p.a, std::min(p.b, 2 * p.a) / N), false, 0, false, 0, false); break;
    case Shape::torus: rings(lin(0, 2 * pi, N, 0, N - 1), steps_for(2 * pi * p.a, 2 * pi * p.b / N), false, 0, false, 0, true); break;
    case Shape::moebius: {
      const double w = p.b;
      const int nv = steps_for(2 * pi * p.a, 2 * w / N);
      std::vector<index_t> id(static_cast<std::size_t>(N + 1) * nv);
      for (int j = 0; j < nv; ++j)
        for (int i = 0; i <= N; ++i) id[static_cast<std::size_t>(j) * (N + 1) + i] = b.vertex(-w + 2 * w * i / N, 2 * pi * j / nv);
      // column nv is column 0 with s mirrored: X(s, 2 pi) = X(-s, 0)
      auto V = [&](int i, int j) { return j == nv ? id[static_cast<std::size_t>(N - i)] : id[static_cast<std::size_t>(j) * (N + 1) + i]; };
      for (int j = 0; j < nv; ++j)
        for (int i = 0; i < N; ++i) {
          const double s1 = -w + 2 * w * i / N, s2 = -w + 2 * w * (i + 1) / N, v1 = 2 * pi * j / nv, v2 = 2 * pi * (j + 1) / nv;
          b.tri(V(i, j), V(i + 1, j), V(i + 1, j + 1), s1, v1, s2, v1, s2, v2);
          b.tri(V(i, j), V(i + 1, j + 1), V(i, j + 1), s1, v1, s2, v2, s1, v2);
        }
      break;
    }
  }
  return std::move(b.mesh);
}

}  // namespace lfsrecon
