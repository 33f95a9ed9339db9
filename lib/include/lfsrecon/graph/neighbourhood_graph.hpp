// Step 2 of Algorithm 1 (Scheffer & Vahrenhold 2011, after Dumitriu et al.): the neighbourhood
// graph on the samples, s1-s2 an edge iff |s1 s2| <= c * max(phi(s1), phi(s2)) (rule max, the
// paper's). Options: rule min (|s1 s2| <= c * min(phi), i.e. each endpoint lies in the other's
// ball) and rule mutual (the max-rule edge is kept only if s1 and s2 are among each other's k
// nearest neighbours; needs the kNN lists) for noisy data where one large phi bridges a gap.
//
// Distances: everywhere the same double formula d2 = dx*dx + dy*dy + dz*dz on coordinates widened to
// double (no FMA: the project builds with -ffp-contract=off), compared as d2 <= r*r with
// r = c * phi(s) in double. So an edge at distance exactly c*phi is kept, and the answer does not
// depend on which search structure produced the candidate.
//
// Algorithm: one ball query of radius c*phi(s) per sample. When a KnnResult is given and the
// k-th neighbour of s lies strictly farther than c*phi(s) (or the row is padded, i.e. holds all
// n-1 other points), the row already contains the whole ball and no search is run; "strictly"
// matters: with k-th distance == radius, tied points beyond the row may belong to the ball. The
// remaining balls are answered by a nanoflann kd-tree (built only if more than 16 balls need it,
// overlapping the kNN-row pass; fewer are linear scans), searched with a slightly inflated radius
// and every candidate re-decided with the exact formula above. out(s) = ball(s) filtered by the
// rule's symmetric condition; the max rule then adds the transposed pairs with
// r(s) < |st| <= r(t) (none when phi is constant, and then out() is the graph as is). Assembly is
// count-then-fill into prefix-sum positions with each row sorted, so the graph is bit-identical for
// every thread count.
//
// Samples with non-finite phi are degenerate: they get no edges at all (they are counted).
// Complexity: O(n log n) for the tree (if needed) + O(n k + sum of ball sizes) expected; memory
// O(n + |E|) (about 8n + 4|out| + 4|E| bytes besides the result when phi varies).
// Thread-safety: reentrant; runs in the caller's task arena.
#pragma once
#include <cstddef>
#include <cstdint>
#include <span>

#include "lfsrecon/core/point_view.hpp"
#include "lfsrecon/graph/csr_graph.hpp"
#include "lfsrecon/knn/knn.hpp"

namespace lfsrecon {

enum class EdgeRule : unsigned char {
  max,     ///< |st| <= c * max(phi(s), phi(t)) (the paper's rule)
  min,     ///< |st| <= c * min(phi(s), phi(t))
  mutual,  ///< rule max, and s, t are in each other's kNN rows (requires knn)
};

struct NeighbourhoodGraphOptions {
  double c = 2.5;  ///< >= 2 keeps the local Delaunay edges (pipeline.md §2.2); 2.5 leaves slack
  EdgeRule rule = EdgeRule::max;
};

struct NeighbourhoodGraphDiagnostics {
  std::size_t edges = 0;                ///< undirected edges
  std::size_t max_degree = 0;
  double mean_degree = 0.0;             ///< 2|E| / n
  std::size_t queries_from_knn = 0;     ///< balls answered completely by the kNN row
  std::size_t queries_from_tree = 0;    ///< balls that needed a search (kd-tree or, if <= 16, a linear scan)
  std::size_t isolated = 0;             ///< vertices of degree 0 (degenerate ones included)
  std::size_t degenerate = 0;           ///< samples with non-finite phi (no edges by contract)
};

struct NeighbourhoodGraph {
  CsrGraph graph;
  NeighbourhoodGraphDiagnostics diagnostics;
};

/// Builds the neighbourhood graph. `knn` may be null (every ball is then a tree query); when given
/// it must be the kNN result of exactly these points (size n). Throws Error(invalid_argument) when
/// phi.size() != points.size(), a phi is negative, a coordinate is non-finite, c is not a positive
/// finite number, knn has the wrong size, or rule mutual is asked for without knn.
NeighbourhoodGraph neighbourhood_graph(const PointView& points, std::span<const double> phi, const KnnResult* knn,
                                       const NeighbourhoodGraphOptions& options = {});

}  // namespace lfsrecon
