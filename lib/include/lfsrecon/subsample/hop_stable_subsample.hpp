// Step 3 of Algorithm 1: a maximal k-hop-stable subsample S_sub of the neighbourhood graph G:
// any two chosen vertices are more than k hops apart, and every vertex is within k hops of a
// chosen one. We return the lexicographically-first maximal independent set of G^k for a fixed
// priority order: (priority[v], v) ascending, i.e. what the greedy scan "take v unless a chosen
// vertex is within k hops" produces in that order (pipeline.md §2.3).
//
// Priorities: coordinate_priorities() hashes the bit patterns of a point's coordinates
// (splitmix64), so the same points give the same subsample however the input file is ordered;
// only exact duplicates fall back to their index. Without given priorities a hash of the index is
// used (depends on input order).
//
// hop_stable_subsample() is parallel (rounds of deterministic reservations, Blelloch, Fineman &
// Shun, SPAA 2012): an undecided vertex joins when every higher-priority vertex of its k-ball is
// already excluded; then the balls of the joiners are excluded. Decisions read a state frozen at the
// start of the round, so the result AND the round count are the same for any thread count, and the
// set equals hop_stable_subsample_sequential() exactly. A vertex that was blocked by an undecided
// higher-priority vertex re-searches its ball only once that blocker is decided. After 48 rounds
// the rest is finished by the greedy scan (same set): random priorities need ~5-6 rounds on 1e6
// points, adversarial ones (priority = position along a path) would need n / (k + 1).
// Complexity: O(sum over searched vertices of their k-ball) per round, about 1.1 ball searches per
// vertex in total on a planar sample (reported); memory O(n) plus one n-sized stamp array per
// worker thread. No per-vertex allocation.
// Thread-safety: reentrant; runs in the caller's task arena.
#pragma once
#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "lfsrecon/core/point_view.hpp"
#include "lfsrecon/graph/csr_graph.hpp"

namespace lfsrecon {

struct HopStableOptions {
  unsigned hops = 3;             ///< k: chosen vertices are pairwise > k hops apart (0: all vertices)
  std::uint64_t seed = 0;        ///< mixed into the default index-hash priorities
  /// Optional per-vertex priorities (size n; smaller = chosen first, ties by index). Empty: a hash of
  /// (index, seed). Use coordinate_priorities() for input-order independence.
  std::span<const std::uint64_t> priorities = {};
};

struct SubsampleDiagnostics {
  std::size_t sites = 0;
  std::size_t isolated_sites = 0;  ///< chosen vertices of degree 0
  std::size_t rounds = 0;          ///< parallel rounds (0 for the sequential reference)
  std::size_t ball_searches = 0;   ///< bounded BFS runs (work measure)
};

struct SubsampleResult {
  std::vector<index_t> sites;             ///< chosen vertices, ascending
  std::vector<unsigned char> is_site;     ///< n flags
  SubsampleDiagnostics diagnostics;
};

/// splitmix64 finaliser (Steele, Lea & Flood 2014), the mixing step used for every priority.
[[nodiscard]] constexpr std::uint64_t splitmix64(std::uint64_t x) noexcept {
  x += 0x9E3779B97F4A7C15ULL;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
  return x ^ (x >> 31);
}

/// Per-point priorities from the coordinates' bit patterns (coordinates widened to double, -0.0
/// treated as +0.0) and the seed: independent of the points' order in the input.
std::vector<std::uint64_t> coordinate_priorities(const PointView& points, std::uint64_t seed = 0);

/// Parallel version. Throws Error(invalid_argument) when priorities has the wrong size.
SubsampleResult hop_stable_subsample(const CsrGraph& graph, const HopStableOptions& options = {});

/// Sequential greedy reference: scan in priority order, a vertex not yet covered joins and a
/// depth-k BFS covers its ball. Same result as hop_stable_subsample().
SubsampleResult hop_stable_subsample_sequential(const CsrGraph& graph, const HopStableOptions& options = {});

}  // namespace lfsrecon
