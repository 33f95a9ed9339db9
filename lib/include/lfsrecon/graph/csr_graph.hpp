// Compressed sparse row (CSR) storage for the undirected graphs of steps 2-5: every vertex's
// neighbours are stored once per direction, sorted ascending, without self loops or duplicates.
// Offsets are 64-bit so that n * mean degree may exceed 2^32 (30M points at degree 150 would);
// neighbour ids stay 32-bit index_t. Memory: 8(n+1) + 4 * 2|E| bytes.
// Thread-safety: the type is plain data; concurrent reads are safe.
#pragma once
#include <cstddef>
#include <cstdint>
#include <span>
#include <utility>
#include <vector>

#include "lfsrecon/core/types.hpp"

namespace lfsrecon {

struct CsrGraph {
  std::vector<std::uint64_t> offsets;  ///< n + 1 entries (empty for the empty graph)
  std::vector<index_t> neighbours;     ///< offsets[n] entries; row v = [offsets[v], offsets[v+1])

  [[nodiscard]] std::size_t vertex_count() const noexcept { return offsets.empty() ? 0 : offsets.size() - 1; }
  /// Undirected edges (each stored twice).
  [[nodiscard]] std::size_t edge_count() const noexcept { return neighbours.size() / 2; }
  [[nodiscard]] std::size_t degree(std::size_t v) const noexcept {
    return static_cast<std::size_t>(offsets[v + 1] - offsets[v]);
  }
  [[nodiscard]] std::span<const index_t> neighbours_of(std::size_t v) const noexcept {
    return {neighbours.data() + offsets[v], degree(v)};
  }
};

/// Builds the symmetric CSR graph on n vertices from an undirected edge list. Self loops are dropped,
/// duplicates (in either direction) merged. O(|E| log |E|), sequential; meant for tests, tools and
/// small graphs. Throws Error(invalid_argument) when an endpoint is >= n.
CsrGraph make_undirected_csr(std::size_t n, std::span<const std::pair<index_t, index_t>> edges);

/// Checks the CSR invariants (offsets monotone and consistent, ids < n, rows strictly ascending,
/// no self loops, symmetric). O(|E| log d). Throws Error(invalid_argument) naming the first
/// violation; returns normally otherwise.
void validate_csr(const CsrGraph& graph);

}  // namespace lfsrecon
