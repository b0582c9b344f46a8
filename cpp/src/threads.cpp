#include "dcdc/threads.hpp"

#include <omp.h>
#include <pthread.h>

#include <atomic>
#include <cstdlib>
#include <stdexcept>
#include <string>

#include "parallel.hpp"

namespace dcdc {
namespace {

std::atomic<int> g_threads{0};          // 0: not set, HardwareThreads()
std::atomic<bool> g_forked{false};      // in a child forked after the pool existed
thread_local int t_limit = 0;           // LimitThisThread's, 0: none

void MarkForked() { g_forked.store(true); }

// Registered once, before the first parallel region creates the pool.
bool RegisterForkHandler() {
  pthread_atfork(nullptr, nullptr, &MarkForked);
  return true;
}

}  // namespace

int HardwareThreads() {
  const int n = omp_get_num_procs();
  return n >= 1 ? n : 1;
}

// DCDC_THREADS when it is a whole number from 1 to 1024, else 0 (the
// Python package reports a bad value; the core falls back to the cores).
int FromEnvironment() {
  const char* text = std::getenv("DCDC_THREADS");
  if (text == nullptr || *text == '\0') return 0;
  char* end = nullptr;
  const long n = std::strtol(text, &end, 10);
  return (*end == '\0' && n >= 1 && n <= 1024) ? static_cast<int>(n) : 0;
}

int Threads() {
  const int n = g_threads.load(std::memory_order_relaxed);
  if (n >= 1) return n;
  static const int from_environment = FromEnvironment();
  return from_environment >= 1 ? from_environment : HardwareThreads();
}

void SetThreads(int n) {
  if (n < 1 || n > 1024)
    throw std::invalid_argument("threads = " + std::to_string(n) + ": must be between 1 and 1024");
  g_threads.store(n);
}

void LimitThisThread(int n) {
  if (n < 0 || n > 1024)
    throw std::invalid_argument("thread limit = " + std::to_string(n) + ": must be between 0 and 1024");
  t_limit = n;
}

namespace internal {

int ThreadsFor(long long items, long long min_items_per_thread) {
  static const bool registered = RegisterForkHandler();
  (void)registered;
  if (g_forked.load(std::memory_order_relaxed) || omp_in_parallel()) return 1;
  const long long per = min_items_per_thread >= 1 ? min_items_per_thread : 1;
  const long long most = items / per;
  const int t = t_limit >= 1 && t_limit < Threads() ? t_limit : Threads();
  return most < 2 ? 1 : static_cast<int>(most < t ? most : t);
}

}  // namespace internal
}  // namespace dcdc
