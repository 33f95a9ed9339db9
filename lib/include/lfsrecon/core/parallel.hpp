// Thread-count control for the CLI and tests. The library itself never changes global state: its
// parallel loops run in the caller's current tbb::task_arena, so an embedding application limits
// them with its own arena. These helpers are for callers that want a fixed count.
#pragma once
#include <cstddef>
#include <utility>

#include <tbb/task_arena.h>

namespace lfsrecon {

/// Runs f() inside a task arena of `threads` workers (0: the default concurrency). Above the
/// machine's core count TBB lets only as many threads in as a tbb::global_control
/// (max_allowed_parallelism) allows - by default the cores; the CLI sets one for --threads.
/// (Not done here: global_control is process-wide, and the library leaves global state alone.)
template <typename F>
decltype(auto) run_with_threads(int threads, F&& f) {
  tbb::task_arena arena(threads > 0 ? threads : tbb::task_arena::automatic);
  return arena.execute(std::forward<F>(f));
}

/// Worker count of the arena the caller runs in.
inline int current_concurrency() { return tbb::this_task_arena::max_concurrency(); }

}  // namespace lfsrecon
