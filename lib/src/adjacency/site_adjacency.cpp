// Step 5: certified site adjacencies (see site_adjacency.hpp for the rule and its rationale).
#include "lfsrecon/adjacency/site_adjacency.hpp"

#include <algorithm>
#include <string>

#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

#include "lfsrecon/core/error.hpp"

namespace lfsrecon {

std::size_t SiteAdjacency::find(index_t a, index_t b) const noexcept {
  if (a >= graph.vertex_count()) return SIZE_MAX;
  const auto row = graph.neighbours_of(a);
  const auto it = std::lower_bound(row.begin(), row.end(), b);
  if (it == row.end() || *it != b) return SIZE_MAX;
  return static_cast<std::size_t>(graph.offsets[a] + static_cast<std::uint64_t>(it - row.begin()));
}

SiteAdjacency site_adjacency(const CsrGraph& graph, std::span<const index_t> sites, std::span<const index_t> owner,
                             const SiteAdjacencyOptions& options) {
  const std::size_t n = graph.vertex_count();
  if (owner.size() != n)
    throw Error(ErrorCode::invalid_argument, "site_adjacency: owner has " + std::to_string(owner.size()) +
                                                 " entries, expected one per graph vertex (" + std::to_string(n) + ")");
  if (options.w_min == 0) throw Error(ErrorCode::invalid_argument, "site_adjacency: w_min must be >= 1");
  const std::size_t m = sites.size();
  SiteAdjacency out;
  out.sites.assign(sites.begin(), sites.end());
  std::vector<index_t> local(n, invalid_index);
  for (std::size_t i = 0; i < m; ++i) {
    const index_t s = sites[i];
    if (s >= n) throw Error(ErrorCode::invalid_argument, "site_adjacency: site " + std::to_string(i) + " is out of range");
    if (local[s] != invalid_index)
      throw Error(ErrorCode::invalid_argument, "site_adjacency: site " + std::to_string(s) + " is listed twice");
    local[s] = static_cast<index_t>(i);
  }
  // Region index by counting sort (sequential: O(n) and memory bound, not worth a parallel pass).
  out.region_offsets.assign(m + 1, 0);
  std::size_t unowned = 0;
  for (std::size_t v = 0; v < n; ++v) {
    const index_t o = owner[v];
    if (o == invalid_index) {
      ++unowned;
      continue;
    }
    if (o >= n || local[o] == invalid_index)
      throw Error(ErrorCode::invalid_argument,
                  "site_adjacency: owner of vertex " + std::to_string(v) + " is not a listed site");
    ++out.region_offsets[local[o] + 1];
  }
  for (std::size_t i = 0; i < m; ++i) out.region_offsets[i + 1] += out.region_offsets[i];
  out.region_points.resize(out.region_offsets[m]);
  {
    std::vector<std::size_t> fill(out.region_offsets.begin(), out.region_offsets.end() - 1);
    for (std::size_t v = 0; v < n; ++v)
      if (owner[v] != invalid_index) out.region_points[fill[local[owner[v]]]++] = static_cast<index_t>(v);
  }

  // Per site: owners across the region's boundary, sorted and counted. One pass over the regions'
  // edges: each block of sites keeps its certified rows in its own buffer (indexed by block, so the
  // result does not depend on the schedule), then the rows are copied into the CSR. (Two passes,
  // count then fill, read every graph edge twice: 0.35 s of the stage at 1e6 points.)
  constexpr std::size_t kBlock = 256;
  const std::size_t blocks = (m + kBlock - 1) / kBlock;
  struct BlockRows {
    std::vector<index_t> neighbours;      // certified neighbours of the block's sites, row after row
    std::vector<std::uint32_t> witnesses;
  };
  std::vector<BlockRows> block_rows(blocks);
  std::vector<std::uint64_t> row_size(m + 1, 0);
  std::vector<std::uint64_t> witness_total(m, 0), witnessed(m, 0);
  tbb::enumerable_thread_specific<std::vector<index_t>> scratch;
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, blocks, 1), [&](const tbb::blocked_range<std::size_t>& r) {
    std::vector<index_t>& buf = scratch.local();
    for (std::size_t b = r.begin(); b < r.end(); ++b) {
      BlockRows& rows = block_rows[b];
      for (std::size_t i = b * kBlock; i < std::min(m, (b + 1) * kBlock); ++i) {
        buf.clear();
        for (std::size_t q = out.region_offsets[i]; q < out.region_offsets[i + 1]; ++q) {
          const index_t u = out.region_points[q];
          for (const index_t v : graph.neighbours_of(u)) {
            const index_t ov = owner[v];
            if (ov == invalid_index || ov == owner[u]) continue;
            buf.push_back(local[ov]);
          }
        }
        std::sort(buf.begin(), buf.end());
        std::uint64_t certified = 0, pairs = 0;
        for (std::size_t k = 0; k < buf.size();) {
          std::size_t e = k;
          while (e < buf.size() && buf[e] == buf[k]) ++e;
          ++pairs;
          if (e - k >= options.w_min) {
            rows.neighbours.push_back(buf[k]);
            rows.witnesses.push_back(static_cast<std::uint32_t>(e - k));
            ++certified;
          }
          k = e;
        }
        row_size[i + 1] = certified;
        witness_total[i] = buf.size();
        witnessed[i] = pairs;
      }
    }
  });
  out.graph.offsets.assign(m + 1, 0);
  for (std::size_t i = 0; i < m; ++i) out.graph.offsets[i + 1] = out.graph.offsets[i] + row_size[i + 1];
  out.graph.neighbours.resize(out.graph.offsets[m]);
  out.witnesses.resize(out.graph.offsets[m]);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, blocks, 16), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t b = r.begin(); b < r.end(); ++b) {
      const std::size_t at = out.graph.offsets[b * kBlock];
      std::copy(block_rows[b].neighbours.begin(), block_rows[b].neighbours.end(), out.graph.neighbours.begin() + static_cast<std::ptrdiff_t>(at));
      std::copy(block_rows[b].witnesses.begin(), block_rows[b].witnesses.end(), out.witnesses.begin() + static_cast<std::ptrdiff_t>(at));
    }
  });
  auto& d = out.diagnostics;
  d.sites = m;
  d.unowned_points = unowned;
  std::uint64_t wp = 0, we = 0;
  for (std::size_t i = 0; i < m; ++i) {
    wp += witnessed[i];
    we += witness_total[i];
    d.max_degree = std::max<std::size_t>(d.max_degree, out.graph.degree(i));
  }
  d.witnessed_pairs = static_cast<std::size_t>(wp / 2);
  d.witness_edges = static_cast<std::size_t>(we / 2);
  d.certified_pairs = out.graph.edge_count();
  return out;
}

}  // namespace lfsrecon
