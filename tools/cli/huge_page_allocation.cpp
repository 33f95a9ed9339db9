// The CLI's global operator new: malloc, plus transparent-huge-page advice for every block of
// 2 MiB or more before it is first touched. Why: on a system in THP "madvise" mode (Debian's
// default) each large per-point array of the pipeline is otherwise faulted in 4 KiB at a time, and
// on a virtual machine a fault costs microseconds — at 1e6 points 24% of the end-to-end time went
// to first-touch faults (reconstruct, torus 1e6, 2 threads: 7.8 s -> 5.9 s with the advice,
// peak memory 283 -> 284 MB; the read stage alone 0.65 -> 0.24 s). The library itself never
// changes global state; an embedding program gets the same effect from glibc's tunable
// GLIBC_TUNABLES=glibc.malloc.hugetlb=1 or its own allocator (README, "Library").
// Not compiled into sanitizer builds, whose own operator new checks new/delete pairing.
#include <cstddef>
#include <cstdlib>
#include <new>

#include "../../lib/src/core/memory_layout.hpp"  // advise_huge_pages, the library's own

#if defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(thread_sanitizer) || __has_feature(memory_sanitizer)
#define LFSRECON_CLI_SANITIZED 1
#endif
#endif
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
#define LFSRECON_CLI_SANITIZED 1
#endif

#ifndef LFSRECON_CLI_SANITIZED
#if defined(__GLIBC__)
#include <malloc.h>
#endif
namespace {

constexpr std::size_t huge_advice_from = std::size_t{2} << 20;

#if defined(__GLIBC__)
// The stages free big arrays that the next stage allocates again: blocks up to 32 MiB (glibc's
// largest mmap threshold) come from the heap instead of fresh mappings, and freed heap memory is
// not trimmed, so a later allocation reuses pages that are already faulted in. Measured (1e6 torus,
// 2 threads, 3 runs each, the same settings through GLIBC_TUNABLES alternating with none): system
// time 0.42-0.62 -> 0.34-0.53 s, wall 2.54-2.68 -> 2.47-2.54 s, peak RSS 268-272 -> 272 MB.
const bool heap_tuned = [] {
  (void)mallopt(M_MMAP_THRESHOLD, 32 << 20);
  (void)mallopt(M_TRIM_THRESHOLD, 1 << 30);
  return true;
}();
#endif

void* allocate(std::size_t size, std::size_t alignment) noexcept {
  if (size == 0) size = 1;
  void* p = nullptr;
  if (alignment <= alignof(std::max_align_t)) {
    p = std::malloc(size);
  } else if (posix_memalign(&p, alignment, size) != 0) {
    p = nullptr;
  }
  if (p != nullptr && size >= huge_advice_from) lfsrecon::detail::advise_huge_pages(p, size);
  return p;
}

void* allocate_or_throw(std::size_t size, std::size_t alignment) {
  for (;;) {
    if (void* p = allocate(size, alignment)) return p;
    std::new_handler handler = std::get_new_handler();
    if (handler == nullptr) throw std::bad_alloc();
    handler();
  }
}

}  // namespace

void* operator new(std::size_t size) { return allocate_or_throw(size, 0); }
void* operator new[](std::size_t size) { return allocate_or_throw(size, 0); }
void* operator new(std::size_t size, std::align_val_t a) { return allocate_or_throw(size, static_cast<std::size_t>(a)); }
void* operator new[](std::size_t size, std::align_val_t a) { return allocate_or_throw(size, static_cast<std::size_t>(a)); }
void* operator new(std::size_t size, const std::nothrow_t&) noexcept { return allocate(size, 0); }
void* operator new[](std::size_t size, const std::nothrow_t&) noexcept { return allocate(size, 0); }
void* operator new(std::size_t size, std::align_val_t a, const std::nothrow_t&) noexcept {
  return allocate(size, static_cast<std::size_t>(a));
}
void* operator new[](std::size_t size, std::align_val_t a, const std::nothrow_t&) noexcept {
  return allocate(size, static_cast<std::size_t>(a));
}

void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete[](void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t, const std::nothrow_t&) noexcept { std::free(p); }
#endif
