// Numeric and closed-form local feature size (Definition 2). See lfs_truth.hpp for the contract
// and TRUTH.md for the derivations. The numeric medial axes are sampled by shrinking balls
// (Ma, Bae, Choi, Nguyen, Bessmeltsev 2012 style): start from a huge ball touching y in direction u
// and replace it by the ball through y and the nearest dense point inside it, until it is empty.
// Every dense point is processed independently (parallel, output by index: deterministic).
#include "lfsrecon/sample/lfs_truth.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>

#include "lfsrecon/core/error.hpp"
#include "sample_detail.hpp"

namespace lfsrecon {
using namespace detail::sample;

struct LfsTruth::Impl {
  ShapeParams shape;
  bool closed_form = false;
  bool numeric = false;
  std::unique_ptr<KdTree> medial;        // samples of M_Gamma
  std::unique_ptr<KdTree> curve;         // dense boundary polyline points
  std::unique_ptr<KdTree> curve_medial;  // samples of M_dGamma
  std::vector<double> curve_d;           // dist(b_j, M_dGamma) for each polyline point
  double curve_d_min = inf;
};

namespace {

// Largest empty ball touching y with centre on the ray y + t u (u unit), emptiness tested against
// the points of `tree`, searched up to t_cap. Returns the radius, or +inf if the ball of radius
// t_cap is empty. Dropping those centres is exact where it matters: an empty ball's centre is at
// distance >= its radius > t_cap from every surface point, so lfs values <= t_cap are unaffected.
double shrinking_ball(const KdTree& tree, const Eigen::Vector3d& y, const Eigen::Vector3d& u, double t_cap) {
  double t = t_cap;
  bool shrunk = false;
  for (int it = 0; it < 200; ++it) {
    const Eigen::Vector3d c = y + t * u;
    const KBest<1> nn = tree.nearest<1>(c);
    if (nn.count == 0) break;
    if (std::sqrt(nn.d[0]) >= t * (1 - 1e-10)) break;  // empty (the touching point itself is at distance t)
    const Eigen::Vector3d w = tree.point(nn.id[0]) - y;
    const double den = 2 * u.dot(w);
    if (!(den > 0)) break;
    const double tn = w.squaredNorm() / den;  // ball through y and the offending point
    if (!(tn < t)) break;
    t = tn;
    shrunk = true;
  }
  return shrunk ? t : inf;
}

std::vector<double> flatten(const std::vector<Eigen::Vector3d>& v) {
  std::vector<double> out(3 * v.size());
  for (std::size_t i = 0; i < v.size(); ++i)
    for (int d = 0; d < 3; ++d) out[3 * i + d] = v[i][d];
  return out;
}

}  // namespace

LfsTruth::LfsTruth(const ShapeParams& shape_in, const LfsTruthOptions& opt) {
  auto impl = std::make_shared<Impl>();
  impl->shape = normalized(shape_in);
  const ShapeParams& p = impl->shape;
  impl->closed_form = has_analytic_lfs(p.shape) && !opt.force_numeric;
  impl->numeric = !impl->closed_form;
  if (impl->numeric) {
    if (opt.surface_points < 100 || opt.boundary_points < 16 || opt.boundary_ball_directions < 2 || opt.curve_ball_directions < 4)
      throw Error(ErrorCode::invalid_argument, "LfsTruthOptions: too few dense points or ball directions");
    Eigen::Vector3d lo, hi;
    bounding_box(p, lo, hi);
    // Medial points whose maximal ball is larger than t_cap are not sampled (see shrinking_ball):
    // the numeric lfs is exact (to discretisation) wherever lfs <= t_cap, else it exceeds t_cap.
    const double t_cap = opt.radius_cap > 0 ? opt.radius_cap : 0.5 * (hi - lo).norm();

    // Dense sample: area-uniform surface points, then the boundary loops (uniform in parameter).
    const std::size_t ns = opt.surface_points;
    std::vector<Eigen::Vector3d> pts(ns), nrm(ns);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, ns, 1024), [&](const auto& r) {
      for (std::size_t i = r.begin(); i != r.end(); ++i) {
        Rng rng(hash64(opt.seed, i));
        double u = 0, v = 0;
        sample_uv(p, rng, u, v);
        const Chart ch = chart(p, u, v);
        pts[i] = ch.x;
        nrm[i] = ch.n;
      }
    });
    const auto loops = boundary_loops(p);
    const std::size_t nb = opt.boundary_points;
    std::vector<Eigen::Vector3d> bx, bt, bc, bn;
    for (const auto& l : loops)
      for (std::size_t j = 0; j < nb; ++j) {
        Eigen::Vector3d x, t, c, n;
        boundary_frame(p, l, l.v0 + (l.v1 - l.v0) * static_cast<double>(j) / static_cast<double>(nb), x, t, c, n);
        bx.push_back(x); bt.push_back(t); bc.push_back(c); bn.push_back(n);
      }
    std::vector<Eigen::Vector3d> all = pts;
    all.insert(all.end(), bx.begin(), bx.end());
    const KdTree dense(flatten(all));

    // M_Gamma: balls tangent at interior points (both sides) and balls touching boundary points
    // in the directions cos(a) n + sin(a) conormal, a in [0, pi] (the normal cone of the surface
    // with boundary at y).
    const int nd = opt.boundary_ball_directions;
    const std::size_t jobs = 2 * ns + bx.size() * static_cast<std::size_t>(nd);
    std::vector<Eigen::Vector3d> centre(jobs);
    std::vector<std::uint8_t> ok(jobs, 0);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, jobs, 256), [&](const auto& r) {
      for (std::size_t k = r.begin(); k != r.end(); ++k) {
        Eigen::Vector3d y, u;
        if (k < 2 * ns) {
          y = pts[k / 2];
          u = (k % 2 ? -1.0 : 1.0) * nrm[k / 2];
        } else {
          const std::size_t j = (k - 2 * ns) / nd, a = (k - 2 * ns) % nd;
          const double ang = pi * static_cast<double>(a) / (nd - 1);
          y = bx[j];
          u = (std::cos(ang) * bn[j] + std::sin(ang) * bc[j]).normalized();
        }
        const double t = shrinking_ball(dense, y, u, t_cap);
        if (std::isfinite(t)) { centre[k] = y + t * u; ok[k] = 1; }
      }
    });
    std::vector<Eigen::Vector3d> med;
    for (std::size_t k = 0; k < jobs; ++k)
      if (ok[k]) med.push_back(centre[k]);
    impl->medial = std::make_unique<KdTree>(flatten(med));

    if (!bx.empty()) {
      // M_dGamma: balls touching the boundary polyline in directions of the curve's normal plane.
      impl->curve = std::make_unique<KdTree>(flatten(bx));
      const int nc = opt.curve_ball_directions;
      const std::size_t cj = bx.size() * static_cast<std::size_t>(nc);
      std::vector<Eigen::Vector3d> cc(cj);
      std::vector<std::uint8_t> cok(cj, 0);
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, cj, 256), [&](const auto& r) {
        for (std::size_t k = r.begin(); k != r.end(); ++k) {
          const std::size_t j = k / nc, a = k % nc;
          const double ang = 2 * pi * static_cast<double>(a) / nc;
          const Eigen::Vector3d u = (std::cos(ang) * bn[j] + std::sin(ang) * bc[j]).normalized();
          const double t = shrinking_ball(*impl->curve, bx[j], u, t_cap);
          if (std::isfinite(t)) { cc[k] = bx[j] + t * u; cok[k] = 1; }
        }
      });
      std::vector<Eigen::Vector3d> cm;
      for (std::size_t k = 0; k < cj; ++k)
        if (cok[k]) cm.push_back(cc[k]);
      impl->curve_medial = std::make_unique<KdTree>(flatten(cm));
      impl->curve_d.assign(bx.size(), inf);
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, bx.size(), 256), [&](const auto& r) {
        for (std::size_t j = r.begin(); j != r.end(); ++j) {
          const KBest<1> nn = impl->curve_medial->nearest<1>(bx[j]);
          if (nn.count) impl->curve_d[j] = std::sqrt(nn.d[0]);
        }
      });
      impl->curve_d_min = *std::min_element(impl->curve_d.begin(), impl->curve_d.end());
    }
  }
  impl_ = std::move(impl);
}

bool LfsTruth::uses_closed_form() const { return impl_->closed_form; }
bool LfsTruth::has_numeric() const { return impl_->numeric; }
const ShapeParams& LfsTruth::shape() const { return impl_->shape; }
std::size_t LfsTruth::medial_sample_count() const { return impl_->medial ? impl_->medial->size() : 0; }

double LfsTruth::operator()(const Eigen::Vector3d& x) const {
  return impl_->closed_form ? lfs_closed_form(impl_->shape, x) : numeric(x);
}

std::vector<double> LfsTruth::evaluate(const PointView& points) const {
  std::vector<double> out(points.size());
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, points.size(), 1024), [&](const auto& r) {
    for (std::size_t i = r.begin(); i != r.end(); ++i) out[i] = (*this)(points.point(i));
  });
  return out;
}

double LfsTruth::numeric(const Eigen::Vector3d& x) const { return std::min(numeric_interior(x), numeric_boundary(x)); }

double LfsTruth::numeric_interior(const Eigen::Vector3d& x) const {
  if (!impl_->numeric) throw Error(ErrorCode::invalid_argument, "LfsTruth: numeric truth not built (closed form in use; set force_numeric)");
  if (impl_->medial->size() == 0) return inf;
  return std::sqrt(impl_->medial->nearest<1>(x).d[0]);
}

double LfsTruth::numeric_boundary(const Eigen::Vector3d& x) const {
  if (!impl_->numeric) throw Error(ErrorCode::invalid_argument, "LfsTruth: numeric truth not built (closed form in use; set force_numeric)");
  if (!impl_->curve) return inf;
  const KdTree& c = *impl_->curve;
  const KBest<1> nn = c.nearest<1>(x);
  double best = impl_->curve_d[nn.id[0]] + std::sqrt(nn.d[0]);
  // only polyline points with |x b| < best - min d can improve: a radius search bounds the scan
  thread_local std::vector<std::pair<index_t, double>> cand;
  c.within(x, best - impl_->curve_d_min, cand);
  for (const auto& [j, d2] : cand) best = std::min(best, impl_->curve_d[j] + std::sqrt(d2));
  return best;
}

double LfsTruth::numeric_boundary_medial_distance(const Eigen::Vector3d& y) const {
  if (!impl_->numeric) throw Error(ErrorCode::invalid_argument, "LfsTruth: numeric truth not built (closed form in use; set force_numeric)");
  if (!impl_->curve_medial || impl_->curve_medial->size() == 0) return inf;
  return std::sqrt(impl_->curve_medial->nearest<1>(y).d[0]);
}

}  // namespace lfsrecon
