"""Plots of a run and of the statistics behind it, as PNG files (matplotlib, Agg).

From a run in the store:

* :func:`plot_progress` - the best sample mean against tests spent, with the
  best seed and the stage boundaries;
* :func:`plot_budget` - each candidate's tests over time, coloured by stage
  (which stage spent the budget where);
* :func:`plot_distribution` - the empirical c.d.f. of the candidates' sample
  means and standard deviations with a normal fit (thesis fig 4.7).

From the objective and the simulator:

* :func:`plot_penalty` - the time penalty p(t) of Eq 5.1 for t0 and q
  (fig 5.2), with the run's candidates placed on it;
* :func:`plot_strategies` - E[mu(selected)] against the deadline for
  single-stage round-robin and two-stage round-robin, round-robin/greedy and
  round-robin/minimum-risk (fig 4.6), by Monte Carlo (engine.statistics.simulation).

Every function writes one file and returns its path.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from scipy import stats

from engine.statistics.planning import StageSpec, best_single_stage, best_two_stage
from engine.statistics.simulation import SyntheticPool, simulate
from knowledge_base.store import Store
from stereo.objective import penalty

DPI = 100
SIZE = (6.4, 4.0)
STRATEGY_DEADLINES = (20, 40, 80, 120, 200)


def _is_seed(origin: str) -> bool:
    return origin.startswith(("seed", "from:"))


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _stage_lines(ax, store: Store, run: int) -> None:
    for idx, name, _guidance, _tests, _n, started in store.stages(run):
        if idx > 0:
            ax.axvline(started, color="0.6", linestyle=":", linewidth=1)
            ax.text(started, 1.0, f" {name}", transform=ax.get_xaxis_transform(),
                    fontsize=7, va="top", color="0.35")


def plot_progress(store: Store, run: int, path: str | Path) -> Path:
    """Best sample mean (candidates with two tests or more) after each test."""
    cands = {c.cid: c for c in store.candidates(run)}
    n: dict[int, int] = defaultdict(int)
    total: dict[int, float] = defaultdict(float)
    xs, best, seed_best = [], [], []
    b = sb = math.nan
    for k, r in enumerate(store.results(run), 1):
        n[r.cid] += 1
        total[r.cid] += r.quality
        if n[r.cid] >= 2:
            # Recomputed over the pool, not a running maximum: a sample mean can fall.
            means = {c: total[c] / n[c] for c in n if n[c] >= 2}
            b = max(means.values())
            seeds = [m for c, m in means.items() if _is_seed(cands[c].origin)]
            sb = max(seeds) if seeds else math.nan
        xs.append(k)
        best.append(b)
        seed_best.append(sb)
    fig, ax = plt.subplots(figsize=SIZE, dpi=DPI)
    ax.step(xs, best, where="post", label="best sample mean in the pool", color="tab:blue")
    ax.step(xs, seed_best, where="post", label="best seed", color="tab:gray", linestyle="--")
    rec = store.run(run)
    if rec.selected:
        sel = [r.quality for r in store.results(run, rec.selected)]
        ax.axhline(float(np.mean(sel)), color="tab:green", linewidth=1,
                   label=f"selected C{rec.selected}: {np.mean(sel):.4g}")
    _stage_lines(ax, store, run)
    ax.set_xlabel("tests spent")
    ax.set_ylabel("objective (mean quality)")
    ax.set_title(f"run {run}: best objective against tests spent", fontsize=10)
    ax.legend(fontsize=8, loc="lower right")
    return _save(fig, path)


def plot_budget(store: Store, run: int, path: str | Path) -> Path:
    """One row per candidate, one mark per test, coloured by the stage that spent it."""
    results = store.results(run)
    cids = sorted({r.cid for r in results})
    row = {c: i for i, c in enumerate(cids)}
    stages = {s[0]: s[1] for s in store.stages(run)}
    fig, ax = plt.subplots(figsize=(SIZE[0], max(3.0, min(9.0, 0.12 * len(cids) + 1.5))),
                           dpi=DPI)
    cmap = plt.get_cmap("tab10")
    for k, idx in enumerate(sorted({r.stage for r in results})):
        mine = [(i, r) for i, r in enumerate(results, 1) if r.stage == idx]
        ax.scatter([i for i, _ in mine], [row[r.cid] for _, r in mine], s=9, marker="|",
                   color=cmap(k % 10), label=stages.get(idx, f"stage {idx}"))
    _stage_lines(ax, store, run)
    ax.set_yticks(range(len(cids)))
    ax.set_yticklabels([f"C{c}" for c in cids], fontsize=6 if len(cids) > 30 else 7)
    ax.set_ylim(-1, len(cids))
    ax.invert_yaxis()
    ax.set_xlabel("test number")
    ax.set_ylabel("candidate")
    ax.set_title(f"run {run}: each candidate's tests over time", fontsize=10)
    ax.legend(fontsize=7, loc="upper right", markerscale=2)
    return _save(fig, path)


def plot_penalty(t0: float, q: float, path: str | Path, *,
                 times: Sequence[float] = (), labels: Sequence[str] = ()) -> Path:
    """p(t) of Eq 5.1 for t0 (seconds) and q (1/second), fig 5.2; ``times`` marked on it."""
    top = max([3 * t0, *[1.1 * t for t in times if math.isfinite(t)]])
    t = np.linspace(0, top, 400)
    p = [penalty(float(x), t0, q) for x in t]
    fig, ax = plt.subplots(figsize=SIZE, dpi=DPI)
    scale, unit = (1e3, "ms") if top < 1 else (1.0, "s")
    ax.plot(t * scale, p, color="tab:red", label=f"p(t), t0 = {t0 * scale:g} {unit}, q = {q:g}/s")
    ax.axvline(t0 * scale, color="0.6", linestyle=":", linewidth=1)
    if len(times):
        ts = np.array([x for x in times if math.isfinite(x)])
        ax.scatter(ts * scale, [penalty(float(x), t0, q) for x in ts], s=18, zorder=3,
                   color="tab:blue", label="candidates' mean time")
        for x, lab in zip(times, labels):
            if lab and math.isfinite(x):
                ax.annotate(lab, (x * scale, penalty(float(x), t0, q)), fontsize=7,
                            xytext=(4, 4), textcoords="offset points")
    ax.set_xlabel(f"time charged to a test ({unit})")
    ax.set_ylabel("penalty p(t)")
    ax.set_ylim(0, 1.05)
    ax.set_title("time penalty function (Eq 5.1, fig 5.2)", fontsize=10)
    ax.legend(fontsize=8)
    return _save(fig, path)


def candidate_moments(store: Store, run: int) -> tuple[np.ndarray, np.ndarray]:
    """Sample means and standard deviations of the candidates with two tests or more."""
    means, sds = [], []
    for q in store.qualities(run).values():
        if len(q) >= 2:
            means.append(float(np.mean(q)))
            sds.append(float(np.std(q, ddof=1)))
    return np.array(means), np.array(sds)


def plot_distribution(store: Store, run: int, path: str | Path) -> Path:
    """Empirical c.d.f. of sample means (a) and standard deviations (b), normal fits (fig 4.7)."""
    means, sds = candidate_moments(store, run)
    fig, axes = plt.subplots(1, 2, figsize=(SIZE[0] * 1.5, SIZE[1]), dpi=DPI)
    for ax, values, what in ((axes[0], means, "sample means"),
                             (axes[1], sds, "sample standard deviations")):
        v = np.sort(values)
        if v.size:
            ax.step(v, np.arange(1, v.size + 1) / v.size, where="post", label="empirical")
            if v.size >= 2 and np.std(v) > 0:
                x = np.linspace(v[0] - 0.1 * np.ptp(v), v[-1] + 0.1 * np.ptp(v), 200)
                mu, sd = float(np.mean(v)), float(np.std(v, ddof=1))
                ax.plot(x, stats.norm.cdf(x, mu, sd), linestyle="--",
                        label=f"normal fit N({mu:.3g}, {sd:.2g}²)")
        ax.set_xlabel(what)
        ax.set_ylabel("cumulative fraction")
        ax.set_title(f"({'a' if ax is axes[0] else 'b'}) {what} of {v.size} candidates",
                     fontsize=9)
        ax.legend(fontsize=7, loc="lower right")
    fig.suptitle(f"run {run}: distribution of candidates (fig 4.7)", fontsize=10)
    return _save(fig, path)


def strategy_curves(pool: SyntheticPool | None = None, *,
                    deadlines: Sequence[int] = STRATEGY_DEADLINES,
                    replications: int = 400, seed: int = 0,
                    r: float | None = None) -> dict[str, list[float]]:
    """E[mu(selected)] per deadline for the four strategies of fig 4.6.

    The two-stage plans use the r, n1, n2 that maximise two-stage round-robin
    (Eq 4.14); the dynamic strategies reuse them (thesis 4.3.4).  Give ``r``
    to fix the first stage's share of the budget: searching it costs most of
    the time here.
    """
    pool = pool or SyntheticPool()
    s0, sv = pool.sigma0**2, pool.sigma**2
    out: dict[str, list[float]] = {k: [] for k in (
        "single-stage round-robin", "two-stage round-robin", "two-stage RR/greedy",
        "two-stage RR/minimum-risk")}
    for T in deadlines:
        n = best_single_stage(T, sigma0_sq=s0, sigma_sq=sv)
        out["single-stage round-robin"].append(
            simulate([StageSpec("s1", "round-robin", T, n)], pool,
                     replications=replications, seed=seed).mean)
        share, n1, n2 = best_two_stage(T, sigma0_sq=s0, sigma_sq=sv, r=r)
        t1 = max(n1, int(share * T))
        for key, g in (("two-stage round-robin", "round-robin"),
                       ("two-stage RR/greedy", "greedy"),
                       ("two-stage RR/minimum-risk", "minimum-risk")):
            plan = [StageSpec("s1", "round-robin", t1, n1), StageSpec("s2", g, T - t1, n2)]
            out[key].append(simulate(plan, pool, replications=replications, seed=seed).mean)
    return out


def plot_strategies(path: str | Path, pool: SyntheticPool | None = None, *,
                    deadlines: Sequence[int] = STRATEGY_DEADLINES, replications: int = 400,
                    seed: int = 0, r: float | None = None) -> Path:
    """Fig 4.6 (or 4.8 with a pool fitted to a run): strategies compared over deadlines."""
    pool = pool or SyntheticPool()
    curves = strategy_curves(pool, deadlines=deadlines, replications=replications, seed=seed,
                             r=r)
    fig, ax = plt.subplots(figsize=SIZE, dpi=DPI)
    for (label, ys), marker in zip(curves.items(), "os^D"):
        ax.plot(list(deadlines), ys, marker=marker, markersize=4, label=label)
    ax.set_xlabel("deadline T (tests)")
    ax.set_ylabel("E[μ(selected)]")
    ax.set_title(f"strategy comparison, f_μ = N({pool.mu0:.3g}, {pool.sigma0:.2g}²), "
                 f"σ = {pool.sigma:.2g}; {replications} replications", fontsize=9)
    ax.legend(fontsize=8, loc="lower right")
    return _save(fig, path)


def pool_from_run(store: Store, run: int) -> SyntheticPool | None:
    """A normal model of the run's candidates (the fit of fig 4.7), or None below 3."""
    means, sds = candidate_moments(store, run)
    if means.size < 3 or np.std(means) <= 0:
        return None
    return SyntheticPool(mu0=float(np.mean(means)), sigma0=float(np.std(means, ddof=1)),
                         sigma=float(np.sqrt(np.mean(sds**2))))
