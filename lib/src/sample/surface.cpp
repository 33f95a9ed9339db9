// Analytic test surfaces: parameters, topology facts, parametrisations, closest points, normals,
// distance to the boundary and closed-form local feature size (Definition 2 of Scheffer &
// Vahrenhold; derivations in TRUTH.md next to this file). All functions are pure and thread-safe.
// Cost: O(1) per call; the ellipsoid projection is a ~100-step bisection (exact to rounding), the
// Möbius strip and saddle projections are a grid scan plus local refinement (a few microseconds).
#include <algorithm>
#include <cmath>
#include <string>

#include "lfsrecon/core/error.hpp"
#include "lfsrecon/sample/surface.hpp"
#include "sample_detail.hpp"

namespace lfsrecon {
namespace detail::sample {
namespace {

double clampd(double x, double lo, double hi) { return std::min(std::max(x, lo), hi); }

// Nearest point of the ellipsoid / ellipse with semi-axes e[0] >= e[1] >= ... > 0 to the point y
// of the first orthant (all y[i] >= 0), m = dimension. The nearest point is x_i = e_i^2 y_i /
// (t + e_i^2) with the Lagrange multiplier t >= -e_min^2; F(t) = sum (e_i y_i / (t + e_i^2))^2 - 1
// is strictly decreasing there, so bisection to adjacent doubles gives it to rounding. When the
// coordinate along the smallest axis is 0 the multiplier may sit at the pole t = -e_min^2 (a
// point inside the focal region, whose two nearest points are mirror images): that candidate is
// tried first, else the problem reduces to one dimension less (Eberly's case analysis).
void ellipsoid_nearest(const double* e, const double* y, int m, double* x) {
  const double em = e[m - 1], em2 = em * em;
  if (y[m - 1] > 0) {
    double s2 = 0;
    for (int i = 0; i < m; ++i) s2 += e[i] * e[i] * y[i] * y[i];
    double lo = -em2 + em * y[m - 1], hi = -em2 + std::sqrt(s2);
    auto f = [&](double t) {
      double s = 0;
      for (int i = 0; i < m; ++i) {
        const double r = e[i] * y[i] / (t + e[i] * e[i]);
        s += r * r;
      }
      return s - 1;
    };
    for (int it = 0; it < 300; ++it) {
      const double mid = 0.5 * (lo + hi);
      if (!(mid > lo && mid < hi)) break;
      if (f(mid) > 0) lo = mid; else hi = mid;
    }
    const double t = 0.5 * (lo + hi);
    for (int i = 0; i < m; ++i) x[i] = e[i] * e[i] * y[i] / (t + e[i] * e[i]);
    return;
  }
  if (m == 1) {
    x[0] = e[0];
    return;
  }
  bool ok = true;
  double s = 0;
  for (int i = 0; i < m - 1; ++i) {
    const double den = e[i] * e[i] - em2;
    if (den <= 0) {
      if (y[i] > 0) ok = false;
      x[i] = 0;
    } else {
      x[i] = e[i] * e[i] * y[i] / den;
      s += (x[i] / e[i]) * (x[i] / e[i]);
    }
  }
  if (ok && s < 1) {
    x[m - 1] = em * std::sqrt(1 - s);
    return;
  }
  x[m - 1] = 0;
  ellipsoid_nearest(e, y, m - 1, x);
}

// Ellipsoid with arbitrary axis order: sort descending, fold into the first octant, restore.
Eigen::Vector3d ellipsoid_closest(const double ax[3], const Eigen::Vector3d& q) {
  int idx[3] = {0, 1, 2};
  std::sort(idx, idx + 3, [&](int i, int j) { return ax[i] > ax[j] || (ax[i] == ax[j] && i < j); });
  double e[3], y[3], x[3];
  for (int k = 0; k < 3; ++k) {
    e[k] = ax[idx[k]];
    y[k] = std::abs(q[idx[k]]);
  }
  ellipsoid_nearest(e, y, 3, x);
  Eigen::Vector3d r;
  for (int k = 0; k < 3; ++k) r[idx[k]] = std::copysign(x[k], q[idx[k]]);
  return r;
}

// Möbius strip: the ruling at phi is the segment C(phi) + s d(phi), |s| <= w, so for fixed phi the
// optimal s is a clamped projection; the remaining 1D problem over phi is scanned on a grid and the
// best local minima refined by golden section.
double moebius_ruling(double R, double w, double phi, const Eigen::Vector3d& q, double& s) {
  const double cp = std::cos(phi), sp = std::sin(phi), h = std::cos(0.5 * phi), k = std::sin(0.5 * phi);
  const Eigen::Vector3d c(R * cp, R * sp, 0), d(h * cp, h * sp, k);
  s = clampd((q - c).dot(d), -w, w);
  return (q - c - s * d).squaredNorm();
}

void moebius_closest(double R, double w, const Eigen::Vector3d& q, double& s_out, double& phi_out) {
  constexpr int n = 96;
  std::array<double, n> f{};
  double s = 0;
  for (int j = 0; j < n; ++j) f[j] = moebius_ruling(R, w, 2 * pi * j / n, q, s);
  std::array<int, n> cand{};
  int nc = 0;
  for (int j = 0; j < n; ++j) {
    const double fl = f[(j + n - 1) % n], fr = f[(j + 1) % n];
    if (f[j] <= fl && f[j] <= fr) cand[nc++] = j;
  }
  std::sort(cand.begin(), cand.begin() + nc, [&](int i, int j) { return f[i] < f[j] || (f[i] == f[j] && i < j); });
  nc = std::min(nc, 3);
  double best = inf;
  const double gr = 0.5 * (std::sqrt(5.0) - 1);
  for (int c = 0; c < nc; ++c) {
    double a = 2 * pi * (cand[c] - 1) / n, b = 2 * pi * (cand[c] + 1) / n;
    double x1 = b - gr * (b - a), x2 = a + gr * (b - a);
    double f1 = moebius_ruling(R, w, x1, q, s), f2 = moebius_ruling(R, w, x2, q, s);
    for (int it = 0; it < 80 && b - a > 1e-15; ++it) {
      if (f1 <= f2) {
        b = x2; x2 = x1; f2 = f1; x1 = b - gr * (b - a); f1 = moebius_ruling(R, w, x1, q, s);
      } else {
        a = x1; x1 = x2; f1 = f2; x2 = a + gr * (b - a); f2 = moebius_ruling(R, w, x2, q, s);
      }
    }
    const double phi = 0.5 * (a + b);
    const double fv = moebius_ruling(R, w, phi, q, s);
    if (fv < best) {
      best = fv;
      s_out = s;
      phi_out = phi;
    }
  }
  phi_out = std::fmod(phi_out, 2 * pi);
  if (phi_out < 0) {  // X(s, phi + 2 pi) = X(-s, phi)
    phi_out += 2 * pi;
    s_out = -s_out;
  }
}

// Saddle z = c (x^2 - y^2) over the disk x^2 + y^2 <= a^2: damped Newton on the squared distance in
// (x, y) from two starts (vertical projection and best coarse grid node), plus the best point of
// the boundary circle (grid + golden section); the overall minimum of the candidates wins.
double saddle_f(double c, double x, double y, const Eigen::Vector3d& q) {
  const double z = c * (x * x - y * y);
  return (x - q.x()) * (x - q.x()) + (y - q.y()) * (y - q.y()) + (z - q.z()) * (z - q.z());
}

void saddle_newton(double a, double c, const Eigen::Vector3d& q, double& x, double& y) {
  double f = saddle_f(c, x, y, q), lambda = 0;
  for (int it = 0; it < 60; ++it) {
    const double z = c * (x * x - y * y), r = z - q.z();
    const double zx = 2 * c * x, zy = -2 * c * y;
    const double gx = 2 * (x - q.x()) + 2 * r * zx, gy = 2 * (y - q.y()) + 2 * r * zy;
    const double hxx = 2 + 2 * zx * zx + 4 * c * r, hyy = 2 + 2 * zy * zy - 4 * c * r, hxy = 2 * zx * zy;
    bool moved = false;
    for (int tries = 0; tries < 30; ++tries) {
      const double A = hxx + lambda, D = hyy + lambda, det = A * D - hxy * hxy;
      if (A > 0 && det > 0) {
        double dx = -(D * gx - hxy * gy) / det, dy = -(A * gy - hxy * gx) / det;
        double nx = x + dx, ny = y + dy;
        const double rr = std::hypot(nx, ny);
        if (rr > a) { nx *= a / rr; ny *= a / rr; }
        const double nf = saddle_f(c, nx, ny, q);
        if (nf <= f) {
          const double step = std::hypot(nx - x, ny - y);
          x = nx; y = ny; f = nf;
          lambda *= 0.25;
          moved = step > 1e-15 * (1 + a);
          break;
        }
      }
      lambda = std::max(2 * lambda, 1e-6 * (std::abs(hxx) + std::abs(hyy) + 1));
    }
    if (!moved) break;
  }
}

void saddle_closest(double a, double c, const Eigen::Vector3d& q, double& x_out, double& y_out) {
  double best = inf;
  auto consider = [&](double x, double y) {
    const double f = saddle_f(c, x, y, q);
    if (f < best) { best = f; x_out = x; y_out = y; }
  };
  // start 1: vertical projection (clamped)
  double x = q.x(), y = q.y();
  const double r0 = std::hypot(x, y);
  if (r0 > a) { x *= a / r0; y *= a / r0; }
  saddle_newton(a, c, q, x, y);
  consider(x, y);
  // start 2: best node of a coarse polar grid
  double gx = 0, gy = 0, gf = saddle_f(c, 0, 0, q);
  for (int i = 1; i <= 6; ++i)
    for (int j = 0; j < 24; ++j) {
      const double rho = a * i / 6, ph = 2 * pi * j / 24;
      const double f = saddle_f(c, rho * std::cos(ph), rho * std::sin(ph), q);
      if (f < gf) { gf = f; gx = rho * std::cos(ph); gy = rho * std::sin(ph); }
    }
  saddle_newton(a, c, q, gx, gy);
  consider(gx, gy);
  // boundary circle
  constexpr int n = 64;
  int jb = 0;
  double fb = inf;
  for (int j = 0; j < n; ++j) {
    const double ph = 2 * pi * j / n, f = saddle_f(c, a * std::cos(ph), a * std::sin(ph), q);
    if (f < fb) { fb = f; jb = j; }
  }
  const double gr = 0.5 * (std::sqrt(5.0) - 1);
  double lo = 2 * pi * (jb - 1) / n, hi = 2 * pi * (jb + 1) / n;
  auto fc = [&](double ph) { return saddle_f(c, a * std::cos(ph), a * std::sin(ph), q); };
  double x1 = hi - gr * (hi - lo), x2 = lo + gr * (hi - lo), f1 = fc(x1), f2 = fc(x2);
  for (int it = 0; it < 80 && hi - lo > 1e-15; ++it) {
    if (f1 <= f2) { hi = x2; x2 = x1; f2 = f1; x1 = hi - gr * (hi - lo); f1 = fc(x1); }
    else { lo = x1; x1 = x2; f1 = f2; x2 = lo + gr * (hi - lo); f2 = fc(x2); }
  }
  const double phb = 0.5 * (lo + hi);
  consider(a * std::cos(phb), a * std::sin(phb));
}

// Distance from q to the circle of radius c centred on the z-axis at height z0.
double circle_distance(const Eigen::Vector3d& q, double c, double z0) {
  return std::hypot(std::hypot(q.x(), q.y()) - c, q.z() - z0);
}

// Nearest point of a boundary curve by a parameter scan and golden-section refinement.
double curve_distance(const ShapeParams& p, const BoundaryLoop& l, const Eigen::Vector3d& q) {
  auto fd = [&](double v) { return (chart(p, l.u_b, v).x - q).squaredNorm(); };
  constexpr int n = 256;
  int jb = 0;
  double fb = inf;
  const double dv = (l.v1 - l.v0) / n;
  for (int j = 0; j < n; ++j) {
    const double f = fd(l.v0 + dv * j);
    if (f < fb) { fb = f; jb = j; }
  }
  const double gr = 0.5 * (std::sqrt(5.0) - 1);
  double lo = l.v0 + dv * (jb - 1), hi = l.v0 + dv * (jb + 1);
  double x1 = hi - gr * (hi - lo), x2 = lo + gr * (hi - lo), f1 = fd(x1), f2 = fd(x2);
  for (int it = 0; it < 80 && hi - lo > 1e-15; ++it) {
    if (f1 <= f2) { hi = x2; x2 = x1; f2 = f1; x1 = hi - gr * (hi - lo); f1 = fd(x1); }
    else { lo = x1; x1 = x2; f1 = f2; x2 = lo + gr * (hi - lo); f2 = fd(x2); }
  }
  return std::sqrt(std::min(fb, fd(0.5 * (lo + hi))));
}

// Distance from P = (p0, p1) (p0, p1 >= 0) to the filled ellipse with semi-axes A >= B >= 0.
double filled_ellipse_distance(double A, double B, double p0, double p1) {
  if (A <= 0) return std::hypot(p0, p1);
  if (B <= 0) return std::hypot(std::max(p0 - A, 0.0), p1);
  if ((p0 / A) * (p0 / A) + (p1 / B) * (p1 / B) <= 1) return 0;
  const double e[2] = {A, B}, y[2] = {p0, p1};
  double x[2];
  ellipsoid_nearest(e, y, 2, x);
  return std::hypot(p0 - x[0], p1 - x[1]);
}

}  // namespace

bool u_periodic(Shape s) { return s == Shape::torus; }

void u_range(const ShapeParams& p, double& u0, double& u1) {
  switch (p.shape) {
    case Shape::sphere: case Shape::ellipsoid: u0 = 0; u1 = pi; return;
    case Shape::hemisphere: u0 = 0; u1 = 0.5 * pi; return;
    case Shape::torus: u0 = 0; u1 = 2 * pi; return;
    case Shape::disk: case Shape::saddle: u0 = 0; u1 = p.a; return;
    case Shape::annulus: u0 = p.b; u1 = p.a; return;
    case Shape::cylinder: u0 = 0; u1 = p.b; return;
    case Shape::moebius: u0 = -p.b; u1 = p.b; return;
  }
  u0 = 0; u1 = 1;
}

Chart chart(const ShapeParams& p, double u, double v) {
  Chart ch;
  const double cv = std::cos(v), sv = std::sin(v);
  switch (p.shape) {
    case Shape::sphere: case Shape::hemisphere: {
      const double R = p.a, cu = std::cos(u), su = std::sin(u);
      ch.n = {su * cv, su * sv, cu};
      ch.x = R * ch.n;
      ch.xu = {R * cu * cv, R * cu * sv, -R * su};
      ch.xv = {-R * su * sv, R * su * cv, 0};
      break;
    }
    case Shape::ellipsoid: {
      const double cu = std::cos(u), su = std::sin(u);
      ch.x = {p.a * su * cv, p.b * su * sv, p.c * cu};
      ch.xu = {p.a * cu * cv, p.b * cu * sv, -p.c * su};
      ch.xv = {-p.a * su * sv, p.b * su * cv, 0};
      ch.n = Eigen::Vector3d(ch.x.x() / (p.a * p.a), ch.x.y() / (p.b * p.b), ch.x.z() / (p.c * p.c)).normalized();
      break;
    }
    case Shape::torus: {
      const double R = p.a, r = p.b, cu = std::cos(u), su = std::sin(u), rho = R + r * cu;
      ch.x = {rho * cv, rho * sv, r * su};
      ch.xu = {-r * su * cv, -r * su * sv, r * cu};
      ch.xv = {-rho * sv, rho * cv, 0};
      ch.n = {cu * cv, cu * sv, su};
      break;
    }
    case Shape::disk: case Shape::annulus:
      ch.x = {u * cv, u * sv, 0};
      ch.xu = {cv, sv, 0};
      ch.xv = {-u * sv, u * cv, 0};
      ch.n = {0, 0, 1};
      break;
    case Shape::cylinder:
      ch.x = {p.a * cv, p.a * sv, u};
      ch.xu = {0, 0, 1};
      ch.xv = {-p.a * sv, p.a * cv, 0};
      ch.n = {cv, sv, 0};
      break;
    case Shape::moebius: {
      const double R = p.a, h = std::cos(0.5 * v), k = std::sin(0.5 * v), rho = R + u * h;
      ch.x = {rho * cv, rho * sv, u * k};
      ch.xu = {h * cv, h * sv, k};
      ch.xv = {-rho * sv - 0.5 * u * k * cv, rho * cv - 0.5 * u * k * sv, 0.5 * u * h};
      ch.n = ch.xu.cross(ch.xv).normalized();
      break;
    }
    case Shape::saddle: {
      const double c = p.c, c2 = std::cos(2 * v), s2 = std::sin(2 * v);
      ch.x = {u * cv, u * sv, c * u * u * c2};
      ch.xu = {cv, sv, 2 * c * u * c2};
      ch.xv = {-u * sv, u * cv, -2 * c * u * u * s2};
      ch.n = Eigen::Vector3d(-2 * c * ch.x.x(), 2 * c * ch.x.y(), 1).normalized();
      break;
    }
  }
  return ch;
}

void sample_uv(const ShapeParams& p, Rng& rng, double& u, double& v) {
  switch (p.shape) {
    case Shape::sphere: u = std::acos(clampd(1 - 2 * rng.uniform(), -1, 1)); v = 2 * pi * rng.uniform(); return;
    case Shape::hemisphere: u = std::acos(clampd(1 - rng.uniform(), 0, 1)); v = 2 * pi * rng.uniform(); return;
    case Shape::ellipsoid: {
      // z = cos(theta) uniform and phi uniform is the sphere's area measure; the ellipsoid's area
      // element in (z, phi) is g(z, phi) <= max(ab, bc, ca): rejection makes it exact.
      const double a = p.a, b = p.b, c = p.c, gmax = std::max({a * b, b * c, c * a});
      for (;;) {
        const double z = clampd(1 - 2 * rng.uniform(), -1, 1), ph = 2 * pi * rng.uniform(), s2 = 1 - z * z;
        const double cp = std::cos(ph), sp = std::sin(ph);
        const double g = std::sqrt(b * b * c * c * s2 * cp * cp + a * a * c * c * s2 * sp * sp + a * a * b * b * z * z);
        if (rng.uniform() * gmax <= g) { u = std::acos(z); v = ph; return; }
      }
    }
    case Shape::torus:
      for (;;) {  // area element r (R + r cos theta) d theta d phi
        const double th = 2 * pi * rng.uniform();
        if (rng.uniform() * (p.a + p.b) <= p.a + p.b * std::cos(th)) { u = th; break; }
      }
      v = 2 * pi * rng.uniform();
      return;
    case Shape::disk: u = p.a * std::sqrt(rng.uniform()); v = 2 * pi * rng.uniform(); return;
    case Shape::annulus: u = std::sqrt(p.b * p.b + rng.uniform() * (p.a * p.a - p.b * p.b)); v = 2 * pi * rng.uniform(); return;
    case Shape::cylinder: u = p.b * rng.uniform(); v = 2 * pi * rng.uniform(); return;
    case Shape::moebius: {
      // area element sqrt((R + s cos(phi/2))^2 + s^2/4) ds dphi (x_s is a unit vector orthogonal to x_phi)
      const double R = p.a, w = p.b, gmax = std::sqrt((R + w) * (R + w) + 0.25 * w * w);
      for (;;) {
        const double s = w * (2 * rng.uniform() - 1), ph = 2 * pi * rng.uniform();
        const double t = R + s * std::cos(0.5 * ph), g = std::sqrt(t * t + 0.25 * s * s);
        if (rng.uniform() * gmax <= g) { u = s; v = ph; return; }
      }
    }
    case Shape::saddle: {
      // area element sqrt(1 + 4 c^2 rho^2) rho d rho d phi; its CDF in rho inverts in closed form
      const double a = p.a, c = p.c, k = 4 * c * c;
      const double top = std::pow(1 + k * a * a, 1.5) - 1;
      const double w = std::pow(1 + rng.uniform() * top, 2.0 / 3.0) - 1;
      u = std::min(a, std::sqrt(std::max(w, 0.0) / k));
      v = 2 * pi * rng.uniform();
      return;
    }
  }
}

std::vector<BoundaryLoop> boundary_loops(const ShapeParams& p) {
  switch (p.shape) {
    case Shape::disk: case Shape::saddle: return {{p.a, 1, 0, 2 * pi}};
    case Shape::annulus: return {{p.a, 1, 0, 2 * pi}, {p.b, -1, 0, 2 * pi}};
    case Shape::hemisphere: return {{0.5 * pi, 1, 0, 2 * pi}};
    case Shape::cylinder: return {{0, -1, 0, 2 * pi}, {p.b, 1, 0, 2 * pi}};
    case Shape::moebius: return {{p.b, 1, 0, 4 * pi}};
    default: return {};
  }
}

void boundary_frame(const ShapeParams& p, const BoundaryLoop& l, double v, Eigen::Vector3d& x,
                    Eigen::Vector3d& tangent, Eigen::Vector3d& conormal, Eigen::Vector3d& normal) {
  const Chart ch = chart(p, l.u_b, v);
  x = ch.x;
  tangent = ch.xv.normalized();
  conormal = (l.sign * (ch.xu - ch.xu.dot(tangent) * tangent)).normalized();
  normal = ch.n;
}

void closest_uv(const ShapeParams& p, const Eigen::Vector3d& q, double& u, double& v) {
  const double rho = std::hypot(q.x(), q.y());
  const double az = rho > 0 ? std::atan2(q.y(), q.x()) : 0.0;
  switch (p.shape) {
    case Shape::sphere: {
      const double n = q.norm();
      u = n > 0 ? std::acos(clampd(q.z() / n, -1, 1)) : 0.0;
      v = az;
      return;
    }
    case Shape::hemisphere: {
      v = az;
      if (q.z() >= 0) { const double n = q.norm(); u = n > 0 ? std::acos(clampd(q.z() / n, -1, 1)) : 0.0; }
      else u = 0.5 * pi;
      return;
    }
    case Shape::ellipsoid: {
      const double ax[3] = {p.a, p.b, p.c};
      const Eigen::Vector3d x = ellipsoid_closest(ax, q);
      u = std::acos(clampd(x.z() / p.c, -1, 1));
      v = std::atan2(x.y() / p.b, x.x() / p.a);
      return;
    }
    case Shape::torus: v = az; u = std::atan2(q.z(), rho - p.a); return;
    case Shape::disk: u = std::min(rho, p.a); v = az; return;
    case Shape::annulus: u = clampd(rho, p.b, p.a); v = az; return;
    case Shape::cylinder: u = clampd(q.z(), 0, p.b); v = az; return;
    case Shape::moebius: moebius_closest(p.a, p.b, q, u, v); return;
    case Shape::saddle: {
      double x = 0, y = 0;
      saddle_closest(p.a, p.c, q, x, y);
      u = std::min(std::hypot(x, y), p.a);
      v = u > 0 ? std::atan2(y, x) : 0.0;
      return;
    }
  }
}

double distance_to_boundary(const ShapeParams& p, const Eigen::Vector3d& x) {
  switch (p.shape) {
    case Shape::disk: case Shape::hemisphere: return circle_distance(x, p.a, 0);
    case Shape::annulus: return std::min(circle_distance(x, p.a, 0), circle_distance(x, p.b, 0));
    case Shape::cylinder: return std::min(circle_distance(x, p.a, 0), circle_distance(x, p.a, p.b));
    case Shape::moebius: case Shape::saddle: return curve_distance(p, boundary_loops(p)[0], x);
    default: return inf;
  }
}

double boundary_distance_lower_bound(const ShapeParams& p, const Eigen::Vector3d& x) {
  const double rho = std::hypot(x.x(), x.y());
  if (p.shape == Shape::saddle) return std::max(0.0, p.a - rho);
  if (p.shape == Shape::moebius) return std::max(0.0, p.b - std::hypot(rho - p.a, x.z()));
  return distance_to_boundary(p, x);
}

// Closed forms of Definition 2 (derivations in TRUTH.md). x is a point of the surface.
double lfs_closed_form(const ShapeParams& p, const Eigen::Vector3d& x) {
  const double rho = std::hypot(x.x(), x.y());
  switch (p.shape) {
    case Shape::sphere: case Shape::hemisphere: return p.a;
    case Shape::torus: return std::min(p.b, rho);
    case Shape::ellipsoid: {
      int idx[3] = {0, 1, 2};
      const double ax[3] = {p.a, p.b, p.c};
      std::sort(idx, idx + 3, [&](int i, int j) { return ax[i] > ax[j] || (ax[i] == ax[j] && i < j); });
      const double e0 = ax[idx[0]], e1 = ax[idx[1]], e2 = ax[idx[2]];
      const double A = (e0 * e0 - e2 * e2) / e0, B = (e1 * e1 - e2 * e2) / e1;
      const double d = filled_ellipse_distance(A, B, std::abs(x[idx[0]]), std::abs(x[idx[1]]));
      return std::hypot(d, x[idx[2]]);
    }
    case Shape::disk: return 2 * p.a - std::min(rho, p.a);
    case Shape::annulus: {
      const double a = p.a, b = p.b, r = clampd(rho, b, a);
      const double d_out = 0.5 * (a - b), d_in = std::min(b, 0.5 * (a - b));
      return std::min({r, d_out + (a - r), d_in + (r - b)});
    }
    case Shape::cylinder: {
      const double z = clampd(x.z(), 0, p.b), db = std::min(p.a, 0.5 * p.b);
      return std::min(p.a, db + std::min(z, p.b - z));
    }
    default: return std::numeric_limits<double>::quiet_NaN();
  }
}

}  // namespace detail::sample

using namespace detail::sample;

ShapeParams normalized(ShapeParams p) {
  auto def = [](double& v, double d) { if (!(v > 0)) v = d; };
  auto bad = [&](const char* what) {
    throw Error(ErrorCode::invalid_argument, std::string("shape ") + std::string(shape_name(p.shape)) + ": " + what);
  };
  if (!std::isfinite(p.a) || !std::isfinite(p.b) || !std::isfinite(p.c)) bad("parameters must be finite");
  switch (p.shape) {
    case Shape::sphere: case Shape::disk: case Shape::hemisphere: def(p.a, 1); p.b = p.c = 0; break;
    case Shape::torus: def(p.a, 1); def(p.b, 0.3); p.c = 0; if (p.b >= p.a) bad("tube radius b must be < centre radius a"); break;
    case Shape::ellipsoid: def(p.a, 1); def(p.b, 0.7); def(p.c, 0.5); break;
    case Shape::annulus: def(p.a, 1); def(p.b, 0.4); p.c = 0; if (p.b >= p.a) bad("inner radius b must be < outer radius a"); break;
    case Shape::cylinder: def(p.a, 0.5); def(p.b, 1.5); p.c = 0; break;
    case Shape::moebius: def(p.a, 1); def(p.b, 0.35); p.c = 0; if (p.b >= p.a) bad("half-width b must be < radius a"); break;
    case Shape::saddle: def(p.a, 1); def(p.c, 0.5); p.b = 0; break;
  }
  return p;
}

namespace {
constexpr std::string_view kNames[] = {"sphere", "torus", "ellipsoid", "disk", "annulus", "hemisphere", "cylinder", "moebius", "saddle"};
}

Shape shape_from_name(std::string_view name) {
  for (std::size_t i = 0; i < std::size(kNames); ++i)
    if (kNames[i] == name) return static_cast<Shape>(i);
  std::string list;
  for (auto n : kNames) list += (list.empty() ? "" : ", ") + std::string(n);
  throw Error(ErrorCode::invalid_argument, "unknown shape '" + std::string(name) + "' (expected one of: " + list + ")");
}

std::string_view shape_name(Shape s) {
  const auto i = static_cast<std::size_t>(s);
  return i < std::size(kNames) ? kNames[i] : std::string_view("unknown");
}

bool has_boundary(Shape s) { return !(s == Shape::sphere || s == Shape::torus || s == Shape::ellipsoid); }
bool has_analytic_lfs(Shape s) { return s != Shape::moebius && s != Shape::saddle; }

SurfaceFacts surface_facts(const ShapeParams& pin) {
  const ShapeParams p = normalized(pin);
  SurfaceFacts f;
  switch (p.shape) {
    case Shape::sphere: f = {2, 0, 1, true, 4 * pi * p.a * p.a}; break;
    case Shape::torus: f = {0, 0, 1, true, 4 * pi * pi * p.a * p.b}; break;
    case Shape::ellipsoid: {
      // area = int_{-1}^{1} int_0^{2 pi} g(z, phi) dphi dz; g is smooth: Simpson in z, midpoint
      // (spectrally accurate for periodic integrands) in phi.
      const double a = p.a, b = p.b, c = p.c;
      constexpr int nz = 2000, nph = 256;
      double total = 0;
      for (int i = 0; i <= nz; ++i) {
        const double z = -1 + 2.0 * i / nz, s2 = 1 - z * z;
        double row = 0;
        for (int j = 0; j < nph; ++j) {
          const double ph = 2 * pi * (j + 0.5) / nph, cp = std::cos(ph), sp = std::sin(ph);
          row += std::sqrt(b * b * c * c * s2 * cp * cp + a * a * c * c * s2 * sp * sp + a * a * b * b * z * z);
        }
        const double wgt = (i == 0 || i == nz) ? 1 : (i % 2 ? 4 : 2);
        total += wgt * row * (2 * pi / nph);
      }
      f = {2, 0, 1, true, total * (2.0 / nz) / 3};
      break;
    }
    case Shape::disk: f = {1, 1, 1, true, pi * p.a * p.a}; break;
    case Shape::annulus: f = {0, 2, 1, true, pi * (p.a * p.a - p.b * p.b)}; break;
    case Shape::hemisphere: f = {1, 1, 1, true, 2 * pi * p.a * p.a}; break;
    case Shape::cylinder: f = {0, 2, 1, true, 2 * pi * p.a * p.b}; break;
    case Shape::moebius: {
      // area = int_0^w int_0^{4 pi} sqrt((R + s cos(phi/2))^2 + s^2/4) dphi ds (the s < 0 half is
      // the phi + 2 pi half); 4 pi-periodic in phi: midpoint; Simpson in s.
      const double R = p.a, w = p.b;
      constexpr int ns = 400, nph = 512;
      double total = 0;
      for (int i = 0; i <= ns; ++i) {
        const double s = w * i / ns;
        double row = 0;
        for (int j = 0; j < nph; ++j) {
          const double t = R + s * std::cos(0.5 * 4 * pi * (j + 0.5) / nph);
          row += std::sqrt(t * t + 0.25 * s * s);
        }
        const double wgt = (i == 0 || i == ns) ? 1 : (i % 2 ? 4 : 2);
        total += wgt * row * (4 * pi / nph);
      }
      f = {0, 1, 1, false, total * (w / ns) / 3};
      break;
    }
    case Shape::saddle: {
      const double k = 4 * p.c * p.c;
      f = {1, 1, 1, true, pi / (1.5 * k) * (std::pow(1 + k * p.a * p.a, 1.5) - 1)};
      break;
    }
  }
  return f;
}

Eigen::Vector3d closest_point(const ShapeParams& pin, const Eigen::Vector3d& x) {
  const ShapeParams p = normalized(pin);
  switch (p.shape) {
    case Shape::sphere: {
      const double n = x.norm();
      return n > 0 ? Eigen::Vector3d(p.a * x / n) : Eigen::Vector3d(0, 0, p.a);
    }
    case Shape::ellipsoid: {
      const double ax[3] = {p.a, p.b, p.c};
      return ellipsoid_closest(ax, x);
    }
    case Shape::torus: {
      // nearest core-circle point (any on the z-axis), then radially out by r
      const double rho = std::hypot(x.x(), x.y());
      const Eigen::Vector3d e = rho > 0 ? Eigen::Vector3d(x.x() / rho, x.y() / rho, 0) : Eigen::Vector3d(1, 0, 0);
      const Eigen::Vector3d c = p.a * e, d = x - c;
      const double dn = d.norm();
      return c + p.b * (dn > 0 ? Eigen::Vector3d(d / dn) : e);
    }
    default: {
      double u = 0, v = 0;
      closest_uv(p, x, u, v);
      if (p.shape == Shape::saddle) {  // keep the exact (x, y) of the search, not its polar round trip
        double sx = 0, sy = 0;
        saddle_closest(p.a, p.c, x, sx, sy);
        return {sx, sy, p.c * (sx * sx - sy * sy)};
      }
      return chart(p, u, v).x;
    }
  }
}

Eigen::Vector3d surface_normal(const ShapeParams& pin, const Eigen::Vector3d& x) {
  const ShapeParams p = normalized(pin);
  const Eigen::Vector3d q = closest_point(p, x);
  switch (p.shape) {
    case Shape::sphere: case Shape::hemisphere: return q / p.a;
    case Shape::ellipsoid: return Eigen::Vector3d(q.x() / (p.a * p.a), q.y() / (p.b * p.b), q.z() / (p.c * p.c)).normalized();
    case Shape::torus: {
      const double rho = std::hypot(q.x(), q.y());
      const Eigen::Vector3d c = rho > 0 ? Eigen::Vector3d(p.a * q.x() / rho, p.a * q.y() / rho, 0) : Eigen::Vector3d(p.a, 0, 0);
      return (q - c) / p.b;
    }
    case Shape::disk: case Shape::annulus: return {0, 0, 1};
    case Shape::cylinder: {
      const double rho = std::hypot(q.x(), q.y());
      return rho > 0 ? Eigen::Vector3d(q.x() / rho, q.y() / rho, 0) : Eigen::Vector3d(1, 0, 0);
    }
    case Shape::saddle: return Eigen::Vector3d(-2 * p.c * q.x(), 2 * p.c * q.y(), 1).normalized();
    case Shape::moebius: {
      double u = 0, v = 0;
      closest_uv(p, x, u, v);
      return chart(p, u, v).n;
    }
  }
  return {0, 0, 1};
}

double boundary_distance(const ShapeParams& pin, const Eigen::Vector3d& x) {
  return distance_to_boundary(normalized(pin), x);
}

void bounding_box(const ShapeParams& pin, Eigen::Vector3d& lo, Eigen::Vector3d& hi) {
  const ShapeParams p = normalized(pin);
  switch (p.shape) {
    case Shape::sphere: hi = {p.a, p.a, p.a}; lo = -hi; return;
    case Shape::ellipsoid: hi = {p.a, p.b, p.c}; lo = -hi; return;
    case Shape::torus: hi = {p.a + p.b, p.a + p.b, p.b}; lo = -hi; return;
    case Shape::disk: case Shape::annulus: hi = {p.a, p.a, 0}; lo = -hi; return;
    case Shape::hemisphere: hi = {p.a, p.a, p.a}; lo = {-p.a, -p.a, 0}; return;
    case Shape::cylinder: hi = {p.a, p.a, p.b}; lo = {-p.a, -p.a, 0}; return;
    case Shape::saddle: {
      const double z = p.c * p.a * p.a;
      hi = {p.a, p.a, z}; lo = -hi; return;
    }
    case Shape::moebius: {
      // x, y extremes are not at grid nodes exactly: scan finely, then pad by far more than the
      // scan's error (second order in the step).
      const double R = p.a, w = p.b;
      lo = Eigen::Vector3d::Constant(inf);
      hi = -lo;
      for (int i = 0; i <= 8; ++i)
        for (int j = 0; j < 4096; ++j) {
          const Eigen::Vector3d x = chart(p, -w + 2 * w * i / 8, 2 * pi * j / 4096).x;
          lo = lo.cwiseMin(x);
          hi = hi.cwiseMax(x);
        }
      const double pad = 1e-5 * (R + w);
      lo.x() -= pad; lo.y() -= pad; hi.x() += pad; hi.y() += pad;
      lo.z() = -w; hi.z() = w;
      return;
    }
  }
}

double lfs_analytic(const ShapeParams& pin, const Eigen::Vector3d& x) {
  const ShapeParams p = normalized(pin);
  if (!has_analytic_lfs(p.shape))
    throw Error(ErrorCode::invalid_argument, std::string("lfs_analytic: no closed form for shape ") + std::string(shape_name(p.shape)) + " (use LfsTruth)");
  return lfs_closed_form(p, closest_point(p, x));
}

}  // namespace lfsrecon
