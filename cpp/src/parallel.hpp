// ParallelFor: the one way the core runs independent items on its threads
// (dcdc/threads.hpp). Internal to the core.
#pragma once

#include <exception>

namespace dcdc::internal {

// Threads to use for `items` items when each thread should get at least
// `min_items_per_thread` of them (small loops stay on the calling thread:
// waking the pool costs more than they do). 1 inside a parallel region
// (no nesting) and in a forked child (dcdc/threads.hpp).
int ThreadsFor(long long items, long long min_items_per_thread);

// body(i) for every i in [0, n), each exactly once, on up to Threads()
// threads with a static partition: thread t takes one contiguous range.
// body must write only item i's own state. An exception from body is
// rethrown on the calling thread after the loop: the one of the lowest i,
// whatever the schedule.
template <class Body>
void ParallelFor(long long n, Body&& body, long long min_items_per_thread = 1) {
  const int threads = ThreadsFor(n, min_items_per_thread);
  if (threads <= 1) {
    for (long long i = 0; i < n; ++i) body(i);
    return;
  }
  std::exception_ptr error;
  long long error_at = n;
#pragma omp parallel for schedule(static) num_threads(threads)
  for (long long i = 0; i < n; ++i) {
    try {
      body(i);
    } catch (...) {
#pragma omp critical(dcdc_parallel_for_error)
      if (i < error_at) {
        error_at = i;
        error = std::current_exception();
      }
    }
  }
  if (error) std::rethrow_exception(error);
}

}  // namespace dcdc::internal
