// The core's threads: how many every parallel loop of dcdc uses.
//
// dcdc runs its independent work (a certificate's segments and pairs, the
// simulator's vehicles, a bank's vehicles, the fit's residual blocks) on
// one pool, OpenMP's, that the core owns. Every result is the same for any
// thread count: each parallel loop writes its items into their own slots
// and every reduction (a minimum, a maximum, a count, "the first agent
// that ...") is taken afterwards in item order, so the arithmetic and its
// order do not depend on the schedule (docs/architecture.md, "Threads").
//
// In a process forked from one that has used the pool (Python's
// multiprocessing "fork"), the pool's threads do not exist: there every
// loop runs on the calling thread alone, with the same results.
#pragma once

namespace dcdc {

// The machine's cores this process may run on (its affinity), at least 1.
int HardwareThreads();

// The number of threads each parallel loop uses, at least 1. Default: the
// DCDC_THREADS environment variable when it is a whole number from 1 to
// 1024, else HardwareThreads(). The dcdc commands' --threads N sets it.
int Threads();

// Sets Threads(); throws std::invalid_argument unless 1 <= n <= 1024.
void SetThreads(int n);

// The parallel loops called from this OS thread use at most n threads (0:
// no limit, the default). For a caller that already runs core work side by
// side on its own threads (dcdc.threads.map_in_order): its k threads each
// limited to Threads() / k keep the machine at Threads() threads, not k
// times that. Results do not depend on it. Throws std::invalid_argument
// unless 0 <= n <= 1024.
void LimitThisThread(int n);

}  // namespace dcdc
