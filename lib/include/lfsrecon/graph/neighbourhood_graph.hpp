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
// Algorithm: the candidates of s are C(s) = kNN row(s) u ball(s, c*phi(s)); s keeps t in C(s) when
// the rule holds. The row alone holds the ball when its k-th neighbour lies strictly farther than
// c*phi(s) or the row is padded (it holds all n-1 other points); "strictly" matters: with k-th
// distance == radius, tied points beyond the row may belong to the ball. The other balls are
// answered by a uniform grid over the bounding cube, points sorted by the Morton code of their cell
// (a query visits <= 27 cells of the level that fits its radius, each a contiguous key range), and
// every candidate is decided with the exact formula above. The rules are symmetric, so an edge is
// found from both ends whenever each lies in the other's candidate set; for rule max the remaining
// pairs (t in ball(s), s neither in ball(t) nor in row(t)) are recorded by s for row t and merged
// in from a sorted list.
// "s in row(t)" is known without reading row(t) when |st|^2 is below the squared distance the kNN
// result gives for row(t)'s last entry; those distances are checked against the points, and on any
// mismatch the shortcut is dropped (the graph stays exact). Above 4096 points the rows are
// processed in the grid's Morton order (cache locality); each row's kept members are a bit mask
// over the kNN row until the CSR, with 64-bit offsets from a prefix sum, is written once in vertex
// order. Every phase works on fixed blocks, so the graph is bit-identical for every thread count.
// Large arrays are advised as transparent huge pages (first-touch page faults dominate otherwise).
//
// Requirements on knn: the exact kNN rows of these points (as every KnnMethod returns); a row
// naming the same point twice is rejected. knn->dist2 may be empty (a caller that freed it to save
// 8 bytes per neighbour): the reach of each row is then computed from the points with the kNN
// contract's formula, which gives the same bits, so the graph is the same.
//
// Samples with non-finite phi are degenerate: they get no edges at all (they are counted).
// Complexity: O(n) for the grid (radix sort) + O(n k + sum of ball sizes) expected; memory besides
// the result about 32n (points) + 8n (grid keys) + 8n (row reach) + 4n ceil(k/32) (masks) + 5n bytes.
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
  std::size_t queries_from_tree = 0;    ///< balls that needed a search (Morton grid; linear scan when n <= 4096)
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
