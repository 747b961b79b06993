"""Plots of a run and of the statistics behind it, as PNG files (matplotlib, Agg).

From a run in the store:

* :func:`plot_progress` - the incumbent (best score so far) against tests
  spent, with the best seed, the selected candidate and the stage boundaries;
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

From a run's parameters (any algorithm whose space the run recorded):

* :func:`plot_slices` - every test's quality against each parameter;
* :func:`plot_importance` - :func:`parameter_importance`, the share of the
  variance of the candidates' scores each parameter explains on its own;
* :func:`plot_channels` - scores by channel count (the edgel matcher).

:func:`run_figures` writes all that apply to a run (the penalty curve only
for the built-in stereo objectives; strategy deadlines around the run's budget).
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
from scipy import special

from engine.statistics.blocked import result_scores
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


def _sign(store: Store, run: int) -> tuple[float, str]:
    direction = (store.run(run).config or {}).get("direction") or "quality"
    return (-1.0, "cost") if direction == "minimize" else (1.0, "score")


def plot_progress(store: Store, run: int, path: str | Path, *, points: int = 200) -> Path:
    """The incumbent against tests spent: after each test, the candidate (of two tests or
    more) with the best score so far, drawn at its score from all the run's results,
    so the curve ends at the selected candidate's number in the report."""
    cands = {c.cid: c for c in store.candidates(run)}
    results = store.results(run)
    final = result_scores(results)
    sign, name = _sign(store, run)
    n: dict[int, int] = defaultdict(int)
    xs, inc = [], []
    steps = sorted({max(1, round(k)) for k in np.linspace(1, len(results), min(points, len(results) or 1))})
    for k, r in enumerate(results, 1):
        n[r.cid] += 1
        if k not in steps:
            continue
        now = result_scores(results[:k], rounds=20)
        eligible = [c for c in now if n[c] >= 2]
        if eligible:
            best = max(eligible, key=lambda c: (now[c], -c))
            xs.append(k)
            inc.append(sign * final.get(best, now[best]))
    fig, ax = plt.subplots(figsize=SIZE, dpi=DPI)
    ax.step(xs, inc, where="post", color="tab:blue",
            label=f"incumbent (best {name} so far), at its final {name}")
    seeds = [c for c in final if _is_seed(cands[c].origin)]
    if seeds:
        best_seed = max(seeds, key=lambda c: (final[c], -c))
        ax.axhline(sign * final[best_seed], color="tab:gray", linestyle="--", linewidth=1,
                   label=f"best seed C{best_seed}: {sign * final[best_seed]:.4g}")
    rec = store.run(run)
    if rec.selected and rec.selected in final:
        v = sign * final[rec.selected]
        ax.axhline(v, color="tab:green", linewidth=1, label=f"selected C{rec.selected}: {v:.4g}")
    _stage_lines(ax, store, run)
    ax.set_xlabel("tests spent")
    ax.set_ylabel(f"{name} (on the average image)")
    ax.set_title(f"run {run}: the incumbent against tests spent", fontsize=10)
    ax.legend(fontsize=8, loc="best")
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
                ax.plot(x, special.ndtr((x - mu) / sd), linestyle="--",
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


# ------------------------------------------------------------ parameter plots

def _points(store: Store, run: int):
    """(space, [(by-name values of the candidate, its channel count, oriented quality)], sign)."""
    from engine.report.summary import space_of

    space = space_of(store.run(run))
    if space is None:
        return None, [], 1.0
    sign, _ = _sign(store, run)
    texts = {c.cid: c.text for c in store.candidates(run)}
    parsed: dict[int, tuple] = {}
    out = []
    for r in store.results(run):
        if r.cid not in parsed:
            p = space.parse(texts[r.cid])
            parsed[r.cid] = (_flat_values(space, p), p.n_channels)
        values, k = parsed[r.cid]
        out.append((r.cid, values, k, sign * r.quality))
    return space, out, sign


def _flat_values(space, params) -> dict[str, float]:
    """Parameter -> value as the space holds it (decades, choice indices); of several
    channels, the coarsest channel's ("ch1 sigma"), beside the shared ones."""
    out: dict[str, float] = {}
    if params.channels:
        prefix = "ch1 " if space.max_channels > 1 else ""
        for p, v in zip(space.channel, params.channels[0]):
            out[prefix + p.name] = v
    for p, v in zip(space.shared, params.shared):
        out[p.name] = v
    return out


def _parameter_of(space, key: str):
    name = key.split(" ", 1)[-1]
    return next((p for p in (*space.channel, *space.shared) if p.name == name), None)


def plot_slices(store: Store, run: int, path: str | Path) -> Path | None:
    """Quality against each parameter over every test (a slice plot); None without a space."""
    space, pts, sign = _points(store, run)
    if not pts:
        return None
    keys = list(pts[0][1])
    cols = min(3, len(keys))
    rows = math.ceil(len(keys) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(SIZE[0] * 1.4, 2.4 * rows + 0.6), dpi=DPI,
                             squeeze=False)
    q = np.array([p[3] for p in pts])
    order = np.array([i for i in range(len(pts))])
    for ax, key in zip(axes.flat, keys):
        par = _parameter_of(space, key)
        x = np.array([p[1].get(key, np.nan) for p in pts])
        ax.scatter(x, q, s=6, c=order, cmap="viridis", alpha=0.6)
        if par is not None and par.choices:
            ax.set_xticks(range(len(par.choices)))
            ax.set_xticklabels(par.choices, fontsize=7)
        elif par is not None and par.log:
            ticks = np.arange(math.ceil(par.low), math.floor(par.high) + 1)
            ax.set_xticks(ticks)
            ax.set_xticklabels([f"{10.0 ** t:g}" for t in ticks], fontsize=7)
            ax.set_xlim(par.low, par.high)
        ax.set_xlabel(key + (" (log scale)" if par is not None and par.log else ""), fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(keys):]:
        ax.axis("off")
    axes[0][0].set_ylabel("cost" if sign < 0 else "quality", fontsize=8)
    fig.suptitle(f"run {run}: {'cost' if sign < 0 else 'quality'} of every test against each "
                 "parameter (colour: test order)", fontsize=10)
    return _save(fig, path)


def parameter_importance(store: Store, run: int, bins: int = 6) -> dict[str, float]:
    """Share of the variance of candidates' scores explained by each parameter alone.

    For each parameter the tested candidates are grouped by its value (its
    choices, or ``bins`` quantile bins) and the correlation ratio eta^2 =
    between-group / total variance of the scores (engine/statistics/blocked.py, weighted
    by tests) is returned: 0 when the parameter's marginal says nothing, 1 when it
    says everything.  A parameter is only credited with what it explains on its
    own; interactions go to none.
    """
    space, pts, _ = _points(store, run)
    if not pts:
        return {}
    score = result_scores(store.results(run))
    per: dict[int, tuple[dict, int]] = {}
    weight: dict[int, int] = defaultdict(int)
    for cid, values, _k, _q in pts:
        per[cid] = (values, _k)
        weight[cid] += 1
    cids = [c for c in per if c in score]
    if len(cids) < 3:
        return {}
    y = np.array([score[c] for c in cids])
    w = np.array([weight[c] for c in cids], dtype=float)
    total = float(np.sum(w * (y - np.average(y, weights=w)) ** 2))
    keys = list(pts[0][1]) + (["channels"] if space.max_channels > 1 else [])
    out: dict[str, float] = {}
    for key in keys:
        x = np.array([per[c][1] if key == "channels" else per[c][0].get(key, np.nan)
                      for c in cids], dtype=float)
        par = _parameter_of(space, key) if key != "channels" else None
        if key == "channels" or (par is not None and (par.choices or par.integer)) \
                or len(np.unique(x)) <= bins:
            groups = x
        else:
            edges = np.unique(np.quantile(x, np.linspace(0, 1, bins + 1)[1:-1]))
            groups = np.searchsorted(edges, x, side="right")
        between = 0.0
        for g in np.unique(groups):
            m = groups == g
            between += float(w[m].sum() * (np.average(y[m], weights=w[m])
                                           - np.average(y, weights=w)) ** 2)
        out[key] = between / total if total > 0 else 0.0
    return out


def plot_importance(store: Store, run: int, path: str | Path) -> Path | None:
    imp = parameter_importance(store, run)
    if not imp:
        return None
    keys = sorted(imp, key=lambda k: imp[k])
    fig, ax = plt.subplots(figsize=(SIZE[0], max(2.5, 0.35 * len(keys) + 1.2)), dpi=DPI)
    ax.barh(keys, [imp[k] for k in keys], color="tab:purple")
    ax.set_xlim(0, 1)
    ax.set_xlabel("share of the variance of candidates' scores explained alone (η²)")
    ax.set_title(f"run {run}: parameter importance (binned marginals)", fontsize=10)
    ax.tick_params(labelsize=8)
    return _save(fig, path)


def plot_channels(store: Store, run: int, path: str | Path) -> Path | None:
    """Score against channel count (the edgel matcher's candidates); None for one channel."""
    space, pts, sign = _points(store, run)
    if not pts or space.max_channels <= 1:
        return None
    score = result_scores(store.results(run))
    k_of = {cid: k for cid, _v, k, _q in pts}
    fig, ax = plt.subplots(figsize=SIZE, dpi=DPI)
    ks = sorted(set(k_of.values()))
    for k in ks:
        ys = [sign * score[c] for c, kk in k_of.items() if kk == k and c in score]
        ax.scatter(np.full(len(ys), k) + np.linspace(-0.15, 0.15, len(ys)), ys, s=14,
                   alpha=0.7, color="tab:blue")
        if ys:
            ax.hlines(np.max(ys) if sign > 0 else np.min(ys), k - 0.3, k + 0.3, color="tab:red")
    ax.set_xticks(ks)
    ax.set_xlabel("channels")
    ax.set_ylabel("cost" if sign < 0 else "score (quality on the average image)")
    ax.set_title(f"run {run}: candidates' scores by channel count (red: the best)", fontsize=10)
    return _save(fig, path)


def strategy_deadlines_for(store: Store, run: int) -> tuple[int, ...]:
    """Deadlines around the run's own budget (in tests): a quarter, half, it, twice it."""
    cfg = store.run(run).config or {}
    budget = cfg.get("budget") or store.count_results(run) or 100
    out = sorted({max(10, int(round(budget * f))) for f in (0.25, 0.5, 1.0, 2.0)})
    return tuple(out)


def uses_penalty(store: Store, run: int, evaluator=None) -> bool:
    """Whether the run's objective has Eq 5.1's time penalty (the built-in stereo ones)."""
    objective = getattr(evaluator, "objective", None)
    if evaluator is not None:
        return objective is not None and hasattr(objective, "t0")
    algo = (store.run(run).algorithm or "").split(" ")[0]
    return algo in ("stereo", "sgbm") or algo.startswith("edgel")


def run_figures(store: Store, run: int, out: str | Path, *, evaluator=None, rep=None,
                strategy_deadlines=None, strategy_replications: int = 400,
                strategy_r: float | None = None, t0: float | None = None,
                q: float | None = None) -> list[tuple[Path, str]]:
    """Every plot of a run, written into ``out``: [(path, caption)]."""
    out = Path(out)
    sign, name = _sign(store, run)
    figs = [
        (plot_progress(store, run, out / f"run{run}_progress.png"),
         f"The incumbent (the candidate of two tests or more with the best {name} so far) "
         f"against tests spent, each at its {name} from all results; dashed: the best seed; "
         "dotted: stage boundaries."),
        (plot_budget(store, run, out / f"run{run}_budget.png"),
         "Each candidate's tests over time, coloured by the stage that spent them."),
    ]
    if uses_penalty(store, run, evaluator):
        objective = getattr(evaluator, "objective", None)
        t0 = t0 if t0 is not None else getattr(objective, "t0", None)
        q = q if q is not None else getattr(objective, "q", None)
        if t0 is not None and q is not None:
            shown = (rep or {}).get("versus_seed") or []
            figs.append((plot_penalty(
                t0, q, out / f"run{run}_penalty.png",
                times=[r.get("time", math.nan) for r in shown],
                labels=[f"C{r['cid']}" for r in shown]),
                f"Time penalty p(t) of Eq 5.1 for t0 = {t0:g} s, q = {q:g}/s (fig 5.2), with "
                "the best candidates' mean charged time."))
    figs.append((plot_distribution(store, run, out / f"run{run}_distribution.png"),
                 "Empirical c.d.f. of the candidates' sample means and standard deviations "
                 "with normal fits (fig 4.7)."))
    pool = pool_from_run(store, run)
    deadlines = tuple(strategy_deadlines or strategy_deadlines_for(store, run))
    figs.append((plot_strategies(out / f"run{run}_strategies.png", pool, deadlines=deadlines,
                                 replications=strategy_replications, r=strategy_r),
                 f"Monte Carlo comparison of guidance strategies at deadlines "
                 f"{', '.join(map(str, deadlines))} (around this run's budget) "
                 + ("for a normal model fitted to this run's candidates (fig 4.8)." if pool
                    else "for f_mu = N(0, 1), sigma = 1 (fig 4.6).")))
    for fn, file, caption in (
            (plot_slices, "slices", "Every test's value against each parameter (slice plot)."),
            (plot_importance, "importance",
             "Parameter importance: the share of the variance of the candidates' scores that "
             "each parameter explains on its own (correlation ratio η² over its choices or "
             "six quantile bins, weighted by tests; interactions are credited to none)."),
            (plot_channels, "channels", "Candidates' scores by channel count.")):
        p = fn(store, run, out / f"run{run}_{file}.png")
        if p is not None:
            figs.append((p, caption))
    return figs
