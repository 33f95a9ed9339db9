// CSR construction from edge lists and invariant checks (see csr_graph.hpp).
#include "lfsrecon/graph/csr_graph.hpp"

#include <algorithm>
#include <string>

#include "lfsrecon/core/error.hpp"

namespace lfsrecon {

CsrGraph make_undirected_csr(std::size_t n, std::span<const std::pair<index_t, index_t>> edges) {
  std::vector<std::pair<index_t, index_t>> directed;
  directed.reserve(2 * edges.size());
  for (std::size_t e = 0; e < edges.size(); ++e) {
    const auto [a, b] = edges[e];
    if (a >= n || b >= n) {
      throw Error(ErrorCode::invalid_argument, "make_undirected_csr: edge " + std::to_string(e) + " has an endpoint >= " +
                                                   std::to_string(n) + " vertices");
    }
    if (a == b) continue;
    directed.emplace_back(a, b);
    directed.emplace_back(b, a);
  }
  std::sort(directed.begin(), directed.end());
  directed.erase(std::unique(directed.begin(), directed.end()), directed.end());
  CsrGraph g;
  g.offsets.assign(n + 1, 0);
  g.neighbours.reserve(directed.size());
  for (const auto& [a, b] : directed) {
    ++g.offsets[a + 1];
    g.neighbours.push_back(b);
  }
  for (std::size_t v = 0; v < n; ++v) g.offsets[v + 1] += g.offsets[v];
  return g;
}

void validate_csr(const CsrGraph& g) {
  auto fail = [](const std::string& what) { throw Error(ErrorCode::invalid_argument, "validate_csr: " + what); };
  if (g.offsets.empty()) {
    if (!g.neighbours.empty()) fail("no offsets but " + std::to_string(g.neighbours.size()) + " neighbour entries");
    return;
  }
  const std::size_t n = g.vertex_count();
  if (g.offsets[0] != 0) fail("offsets[0] is not 0");
  if (g.offsets[n] != g.neighbours.size()) fail("offsets[n] does not equal the neighbour count");
  for (std::size_t v = 0; v < n; ++v) {
    if (g.offsets[v + 1] < g.offsets[v]) fail("offsets decrease at vertex " + std::to_string(v));
  }
  for (std::size_t v = 0; v < n; ++v) {
    const auto row = g.neighbours_of(v);
    for (std::size_t j = 0; j < row.size(); ++j) {
      const index_t u = row[j];
      if (u >= n) fail("vertex " + std::to_string(v) + " has neighbour id " + std::to_string(u) + " >= n");
      if (u == v) fail("self loop at vertex " + std::to_string(v));
      if (j > 0 && row[j - 1] >= u) fail("row of vertex " + std::to_string(v) + " is not strictly ascending");
      const auto back = g.neighbours_of(u);
      if (!std::binary_search(back.begin(), back.end(), static_cast<index_t>(v))) {
        fail("edge " + std::to_string(v) + "-" + std::to_string(u) + " has no reverse entry");
      }
    }
  }
}

}  // namespace lfsrecon
