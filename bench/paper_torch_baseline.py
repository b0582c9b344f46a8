"""The paper's own toolchain as a reference point: PyTorch SGD on the paper's
loss (lr 0.01, 6000 epochs, 601 times, one thread), against dcdc's fit on the
same problem and the same random admissible starts. Not part of the package:

    pip install torch==2.13.0          # (a CPU wheel; not a dcdc dependency)
    python bench/paper_torch_baseline.py --seeds 5

The weights are the same B-splines (the basis matrix at the 601 times comes
from dcdc), the loss is mean_t |mean_{i in L3} p_i(t) - d(t)|^2, and after
every step the weights are clamped into their bounds (`--project` instead
projects each follower's weights onto its capped simplex by bisection, as an
exact projection must).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

import dcdc


def torch_fit(scenario, start: np.ndarray, epochs: int, lr: float, project: bool) -> tuple[np.ndarray, float]:
    torch.set_num_threads(1)
    d = scenario.deformation()
    team = scenario.team
    n = d.basis.num_control_points
    times = np.linspace(scenario.t0, scenario.tf, 601)
    basis = torch.tensor(np.array([d.basis.dense(t, 0) for t in times]))          # (T, n)
    path = torch.tensor(scenario.path.evaluate(times))                             # (T, 3)
    refs = torch.tensor(team.references.T)                                         # (N, 3)
    boundary = team.boundary_leaders
    alpha = torch.tensor(np.stack([start[d.alpha_offset(s):d.alpha_offset(s) + n]
                                   for s in range(len(boundary))], axis=1), requires_grad=True)
    followers = team.followers
    betas = []
    for f in followers:
        m = len(team.leaders(f))
        w = np.array([[start[d.beta_index(f, j, c)] for j in range(m)] for c in range(n)])
        betas.append(torch.tensor(w, requires_grad=True))                          # (n, m)
    optimiser = torch.optim.SGD([alpha] + betas, lr=lr)
    pure = team.pure_followers

    def loss_fn():
        positions = {}
        a_t = basis @ alpha                                                          # (T, |B|)
        for s, i in enumerate(boundary):
            positions[i] = a_t[:, s:s + 1] * refs[i - 1] + path
        positions[team.core_leader] = path
        for f, w in zip(followers, betas):
            b_t = basis @ w                                                          # (T, m)
            positions[f] = sum(b_t[:, j:j + 1] * positions[l] for j, l in enumerate(team.leaders(f)))
        mean = sum(positions[i] for i in pure) / len(pure)
        return ((mean - path) ** 2).sum(dim=1).mean()

    start_time = time.perf_counter()
    for _ in range(epochs):
        optimiser.zero_grad()
        loss = loss_fn()
        loss.backward()
        optimiser.step()
        with torch.no_grad():
            alpha.clamp_(team.alpha_min, team.alpha_max)
            for f, w in zip(followers, betas):
                lo, hi = team.beta_bounds(f)
                if project:
                    # shift tau per control point so that sum clip(w - tau) = 1
                    a = (w.min(dim=1).values - hi).clone()
                    b = (w.max(dim=1).values - lo).clone()
                    for _ in range(60):
                        mid = (a + b) / 2
                        too_big = (w - mid[:, None]).clamp(lo, hi).sum(dim=1) > 1
                        a = torch.where(too_big, mid, a)
                        b = torch.where(too_big, b, mid)
                    w.copy_((w - ((a + b) / 2)[:, None]).clamp(lo, hi))
                else:
                    w.clamp_(lo, hi)
    seconds = time.perf_counter() - start_time
    params = start.copy()
    a = alpha.detach().numpy()
    for s in range(len(boundary)):
        params[d.alpha_offset(s):d.alpha_offset(s) + n] = a[:, s]
    for f, w in zip(followers, betas):
        w = w.detach().numpy()
        for c in range(n):
            for j in range(w.shape[1]):
                params[d.beta_index(f, j, c)] = w[c, j]
    return params, seconds


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--epochs", type=int, default=6000)
    parser.add_argument("--project", action="store_true")
    args = parser.parse_args()
    scenario = dcdc.load_scenario("paper")
    d = scenario.deformation()
    rows = []
    for seed in range(1, args.seeds + 1):
        start = dcdc.random_start(scenario, seed)
        params, torch_seconds = torch_fit(scenario, start, args.epochs, 0.01, args.project)
        torch_loss = dcdc.paper_loss(d, params, 601)
        plan = dcdc.fit_plan(scenario, start=start)
        rows.append((torch_seconds, torch_loss, d.max_constraint_violation(params),
                     plan.report["seconds"], plan.report["paper_loss"]))
        print(f"seed {seed}: torch {torch_seconds:.2f} s loss {torch_loss:.3g} "
              f"(violation {rows[-1][2]:.2g}); dcdc {plan.report['seconds']:.4f} s "
              f"loss {plan.report['paper_loss']:.3g}; ratio {torch_seconds / plan.report['seconds']:.0f}x",
              flush=True)
    ratios = [r[0] / r[3] for r in rows if r[4] <= r[1]]
    print(f"median torch time {statistics.median(r[0] for r in rows):.2f} s, median dcdc time "
          f"{statistics.median(r[3] for r in rows):.4f} s, ratio at lower loss: median "
          f"{statistics.median(ratios):.0f}x over {len(ratios)} seeds")


if __name__ == "__main__":
    main()
