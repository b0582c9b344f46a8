"""An independent check of the certificates: every pair at every sample."""

import numpy as np


def brute_force_min(plan, dt=0.01):
    """Smallest Chebyshev distance between any two agents of `plan` at the
    times t0, t0 + dt, ..., tf (an upper bound of the true minimum)."""
    t = np.minimum(np.arange(plan.t0, plan.tf + dt / 2, dt), plan.tf)
    p = plan.positions(t)
    gaps = np.abs(p[:, :, None, :] - p[:, None, :, :]).max(axis=3)
    n = p.shape[1]
    gaps[:, np.arange(n), np.arange(n)] = np.inf
    return gaps.min()
