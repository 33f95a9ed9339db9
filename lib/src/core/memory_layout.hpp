// Internal helpers shared by the stages that lay big arrays out for the cache: the Morton
// interleave of 21-bit quantised coordinates, the bounding box such codes quantise over, and
// transparent-huge-page advice for arrays about to be filled. Header-only, no state; not installed.
#pragma once
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <limits>

#if defined(__linux__)
#include <sys/mman.h>
#endif

namespace lfsrecon::detail {

/// Spreads the low 21 bits of v so that bit i lands on bit 3i: code = spread21(x) | spread21(y) << 1
/// | spread21(z) << 2 is the Morton code of (x, y, z).
[[nodiscard]] constexpr std::uint64_t spread21(std::uint64_t v) noexcept {
  v &= 0x1fffff;
  v = (v | v << 32) & 0x1f00000000ffffULL;
  v = (v | v << 16) & 0x1f0000ff0000ffULL;
  v = (v | v << 8) & 0x100f00f00f00f00fULL;
  v = (v | v << 4) & 0x10c30c30c30c30c3ULL;
  v = (v | v << 2) & 0x1249249249249249ULL;
  return v;
}

/// Axis-aligned bounding box, empty (lo = +inf, hi = -inf) until grown. min / max are exact, so
/// boxes merged in any order (a parallel reduction) are the same.
struct Box3 {
  double lo[3] = {std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity(),
                  std::numeric_limits<double>::infinity()};
  double hi[3] = {-std::numeric_limits<double>::infinity(), -std::numeric_limits<double>::infinity(),
                  -std::numeric_limits<double>::infinity()};
  void grow(double px, double py, double pz) noexcept {
    lo[0] = std::min(lo[0], px), hi[0] = std::max(hi[0], px);
    lo[1] = std::min(lo[1], py), hi[1] = std::max(hi[1], py);
    lo[2] = std::min(lo[2], pz), hi[2] = std::max(hi[2], pz);
  }
  void merge(const Box3& b) noexcept {
    for (int d = 0; d < 3; ++d) lo[d] = std::min(lo[d], b.lo[d]), hi[d] = std::max(hi[d], b.hi[d]);
  }
};

/// Marks the 2 MiB-aligned interior of [p, p + bytes) as a transparent-huge-page candidate before
/// it is first touched: in "madvise" THP mode this cuts the first-touch page faults of big arrays
/// by up to 512x (on a virtual machine they can cost more than the work that fills them).
/// Advisory: a refusal changes nothing.
inline void advise_huge_pages(void* p, std::size_t bytes) noexcept {
#if defined(__linux__) && defined(MADV_HUGEPAGE)
  constexpr std::uintptr_t huge = std::uintptr_t{1} << 21;
  const auto begin = (reinterpret_cast<std::uintptr_t>(p) + huge - 1) & ~(huge - 1);
  const auto end = (reinterpret_cast<std::uintptr_t>(p) + bytes) & ~(huge - 1);
  if (end > begin) (void)madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE);
#else
  (void)p, (void)bytes;
#endif
}

}  // namespace lfsrecon::detail
