"""``teacher simulate`` and ``teacher normality``: chapter 4's figures and table 6.5 as tables.

``teacher simulate`` reproduces, for f_mu = N(0, 1) and sigma = 1 (or the pool
given by ``--pool``), the counterparts of figures 4.2-4.6 and 4.8: analytic
values (Eq 4.7, 4.11, 4.13, 4.14) beside Monte Carlo ones, each with its ratio
to the expected upper bound.  ``--replay STORE`` runs the strategies on a
recorded run instead (tables 6.3, 6.4).  ``teacher normality`` prints the
table 6.5 counterpart for a store or a JSON mapping of recorded qualities.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from engine.statistics import planning
from engine.statistics.normality import normality_table
from engine.statistics.planning import StageSpec, upper_bound_expectation
from engine.statistics.simulation import DESIGNS, RecordedPool, SyntheticPool, simulate
from knowledge_base.errors import UsageError

FIGURES = ("4.2", "4.3", "4.4", "4.5", "4.6", "4.8")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "simulate", help="reproduce the thesis's figures 4.2-4.8 by analysis and Monte Carlo",
        description=__doc__.split("\n\n")[1])
    p.add_argument("--reps", type=int, default=1000,
                   help="Monte Carlo replications per value (default 1000; dynamic "
                        "strategies use half)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--figures", default=",".join(FIGURES[:-1]),
                   help=f"which figures, comma-separated from {', '.join(FIGURES)} "
                        "(default all but 4.8; 4.8 is added by --pool)")
    p.add_argument("--deadlines", default="100,200,300,400,500",
                   help="deadlines T in tests for figs 4.6 and 4.8 (default 100,...,500)")
    p.add_argument("--pool", metavar="MU0,SIGMA0,SIGMA",
                   help="the user's pool for fig 4.8: f_mu = N(MU0, SIGMA0^2), test sd SIGMA")
    p.add_argument("--sigma-cv", type=float, default=0.0,
                   help="per-candidate sigma from a gamma distribution with this coefficient "
                        "of variation (default 0: one sigma)")
    p.add_argument("--image-sd", type=float, default=0.0,
                   help="sd of a per-image effect shared by all candidates (default 0)")
    p.add_argument("--design", choices=DESIGNS, default="random",
                   help="random: a new random image per test (thesis); blocked: candidates "
                        "share one image sequence and strategies use paired statistics")
    p.add_argument("--replay", metavar="STORE",
                   help="run the strategies on a recorded run (a store, or a JSON file "
                        "{candidate: [qualities]}) instead of synthetic pools")
    p.add_argument("--run", type=int, help="with --replay STORE: the run (default latest)")
    p.add_argument("--plot", metavar="DIR", help="also write PNG plots into DIR")
    p.set_defaults(func=run_simulate)

    q = subparsers.add_parser(
        "normality", help="Kolmogorov-Smirnov and Geary tests of recorded qualities (table 6.5)")
    q.add_argument("store", metavar="STORE",
                   help="a store, or a JSON file {candidate: [qualities]}")
    q.add_argument("--run", type=int, help="the run (default latest)")
    q.add_argument("--alpha", type=float, default=0.05, help="significance (default 0.05)")
    q.add_argument("--min-points", type=int, default=8,
                   help="skip candidates with fewer results (default 8)")
    q.set_defaults(func=run_normality)


# ---------------------------------------------------------------------------

def _recorded(path: str, run: int | None) -> dict:
    """{candidate: qualities} from a JSON mapping or a TEACHER store."""
    p = Path(path)
    if not p.exists():
        raise UsageError(f"{path} does not exist; give a store or a JSON file of qualities")
    if p.suffix.lower() == ".json":
        try:
            data = json.loads(p.read_text())
        except (OSError, ValueError) as exc:
            raise UsageError(f"{path} is not a JSON mapping of qualities ({exc})") from None
        if not isinstance(data, dict):
            raise UsageError(f"{path} must hold a mapping {{candidate: [qualities]}}")
        return data
    from knowledge_base.store import Store

    with Store.open(p, create=False) as store:
        record = store.run(run) if run is not None else store.latest_run()
        return store.qualities(record.run)


def _table(title: str, header: list[str], rows: list[list], note: str = "") -> None:
    cells = [[str(c) for c in r] for r in rows]
    widths = [max(len(h), *(len(r[i]) for r in cells)) if cells else len(h)
              for i, h in enumerate(header)]
    print(f"\n{title}")
    print("  ".join(h.rjust(w) for h, w in zip(header, widths)))
    for r in cells:
        print("  ".join(c.rjust(w) for c, w in zip(r, widths)))
    if note:
        print(note)


def _fmt(x: float, se: float | None = None) -> str:
    return f"{x:.4f}" if se is None else f"{x:.4f}±{se:.4f}"


def _parse_ints(text: str, what: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise UsageError(f"{what} {text!r}: give integers separated by commas") from None
    if not values or min(values) < 1:
        raise UsageError(f"{what} {text!r}: give positive integers separated by commas")
    return values


def _parse_pool(text: str | None, args) -> SyntheticPool:
    if text is None:
        return SyntheticPool(sigma_cv=args.sigma_cv, image_sd=args.image_sd)
    try:
        mu0, sigma0, sigma = (float(v) for v in text.split(","))
    except ValueError:
        raise UsageError(f"--pool {text!r}: give MU0,SIGMA0,SIGMA such as 0.02,0.005,0.004"
                         ) from None
    if sigma0 <= 0 or sigma < 0:
        raise UsageError(f"--pool {text!r}: SIGMA0 must be > 0 and SIGMA >= 0")
    return SyntheticPool(mu0, sigma0, sigma, sigma_cv=args.sigma_cv, image_sd=args.image_sd)


def strategy_plans(T: int, mu0: float, sigma0_sq: float, sigma_sq: float
                   ) -> dict[str, tuple[list[StageSpec], bool]]:
    """Fig 4.6's strategies with parameters planned from the pool: name -> (plan, dynamic)."""
    n = planning.best_single_stage(T, sigma0_sq=sigma0_sq, sigma_sq=sigma_sq)
    r, n1, n2 = planning.best_two_stage(T, sigma0_sq=sigma0_sq, sigma_sq=sigma_sq)
    t1 = round(r * T)

    def two(second: str) -> list[StageSpec]:
        return [StageSpec("stage 1", "round-robin", t1, n1), StageSpec("stage 2", second, T - t1, n2)]

    return {
        f"single RR (n={n})": ([StageSpec("stage 1", "round-robin", T, n)], False),
        f"two-stage RR (r={r:.2f}, n1={n1}, n2={n2})": (two("round-robin"), False),
        "RR/greedy (same r, n1, n2)": (two("greedy"), True),
        "RR/minimum-risk (same r, n1, n2)": (two("minimum-risk"), True),
        "screening (ours)": ([StageSpec("stage 1", "screening", T, T)], True),
    }


def run_simulate(args) -> int:
    started = time.perf_counter()
    if args.reps < 2:
        raise UsageError(f"--reps {args.reps}: give at least 2 replications")
    figures = [f.strip() for f in args.figures.split(",") if f.strip()]
    unknown = [f for f in figures if f not in FIGURES]
    if unknown:
        raise UsageError(f"--figures: unknown {', '.join(unknown)}; known: {', '.join(FIGURES)}")
    deadlines = _parse_ints(args.deadlines, "--deadlines")
    pool = _parse_pool(None, args)
    user_pool = _parse_pool(args.pool, args) if args.pool else None
    if user_pool is not None and "4.8" not in figures:
        figures.append("4.8")
    plots = _Plots(args.plot) if args.plot else None
    if args.replay:
        _replay(args, deadlines, plots)
    else:
        print(f"Monte Carlo: {args.reps} replications per static value, {max(args.reps // 2, 2)} "
              f"per dynamic one; seed {args.seed}; design {args.design}; "
              f"f_mu = N(0, 1), sigma = 1{_extras(args)}")
        if "4.2" in figures:
            _figure_4_2(args, pool, plots)
        if "4.3" in figures:
            _figure_4_3(args, pool, plots)
        if "4.4" in figures:
            _figure_4_4(args, pool, plots)
        if "4.5" in figures:
            _figure_4_5(args, pool, plots)
        if "4.6" in figures:
            _figure_4_6(args, pool, deadlines, "4.6", plots)
        if "4.8" in figures:
            _figure_4_6(args, user_pool or pool, deadlines, "4.8", plots)
    if plots:
        plots.close()
    print(f"\n({time.perf_counter() - started:.1f} s)")
    return 0


def _extras(args) -> str:
    parts = []
    if args.sigma_cv:
        parts.append(f"per-candidate sigma cv {args.sigma_cv}")
    if args.image_sd:
        parts.append(f"image effect sd {args.image_sd}")
    return "; " + ", ".join(parts) if parts else ""


def _mc(plan, pool, args, dynamic: bool = False, seed_offset: int = 0, prior=None):
    reps = max(args.reps // 2, 2) if dynamic else args.reps
    return simulate(plan, pool, replications=reps, seed=args.seed + seed_offset,
                    design=args.design, prior=prior)


def _figure_4_2(args, pool, plots) -> None:
    T = 100
    ub = upper_bound_expectation(T)
    best = planning.best_single_stage(T)
    rows, xs, ys = [], [], []
    for k, n in enumerate((1, 2, 5, 10, 20, 25, 33, 40, 50, 60, 70, 80, 90, 100)):
        value = planning.single_stage_rr_value(T, n)
        res = _mc([StageSpec("stage 1", "round-robin", T, n)], pool, args, seed_offset=k)
        rows.append([n, f"{T / n:.2f}", _fmt(value), _fmt(res.mean, res.stderr),
                     f"{value / ub:.3f}", "" if T % n == 0 else "*"])
        xs.append(n)
        ys.append((value, res.mean))
    _table(f"Fig 4.2  single-stage round-robin G(RR, T={T}, n): effect of n",
           ["n", "tests each", "Eq 4.11", "Monte Carlo", "/ bound", ""], rows,
           "* T/n is not whole: the simulation gives some candidates one test more than "
           "others, which Eq 4.11 does not model\n"
           f"binary search (4.3.3) picks n = {best}: "
           f"{planning.single_stage_rr_value(T, best):.4f}; expected upper bound (Eq 4.7) "
           f"{ub:.4f}")
    if plots:
        plots.line("fig4_2_effect_of_n", "n", "E[mu(selected)]",
                   {"Eq 4.11": (xs, [y[0] for y in ys]), "Monte Carlo": (xs, [y[1] for y in ys])},
                   title=f"Fig 4.2: single-stage RR, T={T}", hline=ub)


def _figure_4_3(args, pool, plots) -> None:
    T = 100
    ub = upper_bound_expectation(T)
    n = planning.best_single_stage(T)
    r, n1, n2 = planning.best_two_stage(T)
    t1 = round(r * T)
    single = _mc([StageSpec("stage 1", "round-robin", T, n)], pool, args)
    two = _mc([StageSpec("stage 1", "round-robin", t1, n1),
               StageSpec("stage 2", "round-robin", T - t1, n2)], pool, args, seed_offset=1)
    rows = [
        [f"single-stage RR, n={n}", _fmt(planning.single_stage_rr_value(T, n)), "",
         _fmt(single.mean, single.stderr), f"{single.mean / ub:.3f}"],
        [f"two-stage RR, r={r:.2f} n1={n1} n2={n2}",
         _fmt(planning.two_stage_rr_value(T, r, n1, n2)),
         _fmt(planning.multistage_rr_value(T, [r, 1 - r], [n1, n2])),
         _fmt(two.mean, two.stderr), f"{two.mean / ub:.3f}"],
        ["upper bound (Eq 4.7)", _fmt(ub), "", "", "1.000"],
        ["f_mu (a random candidate)", _fmt(0.0), "", "", "0.000"],
    ]
    _table(f"Fig 4.3  single- vs two-stage round-robin, T={T}",
           ["strategy", "Eq 4.11 / 4.14", "Eq 4.13 (numeric)", "Monte Carlo", "/ bound"], rows,
           "Eq 4.14 treats the survivors' stage-1 tests as fresh; Eq 4.13 carries them "
           "(both assume survivors are independent draws from f(k:n)).\n" + (
               f"winner's sample mean {two.selected_mean.mean():.4f} vs honest E[mu|xbar] "
               f"(Eq 4.10) {two.selected_shrunk.mean():.4f} vs true {two.mean:.4f} "
               "(two-stage RR)" if args.design == "random" else
               "blocked design: paired statistics rank the candidates; their absolute "
               "level still carries the shared image sample, so no Eq 4.10 estimate is shown"))
    if plots:
        grid = np.linspace(-3, 5, 400)
        plots.hist("fig4_3_distributions", {
            "single-stage RR (MC)": single.selected_mu, "two-stage RR (MC)": two.selected_mu},
            curves={"upper bound f_best (Eq 4.7)": (grid, planning.upper_bound_pdf(grid, T)),
                    "f_mu": (grid, np.exp(-grid**2 / 2) / np.sqrt(2 * np.pi))},
            title=f"Fig 4.3: distribution of mu(selected), T={T}")


def _figure_4_4(args, pool, plots) -> None:
    T = 100
    ub = upper_bound_expectation(T)
    rows, xs, ys = [], [], []
    for k, r in enumerate((0.1, 0.25, 0.4, 0.5, 0.6, 0.75, 0.9)):
        _, n1, n2 = planning.best_two_stage(T, r=r)
        t1 = round(r * T)
        value = planning.two_stage_rr_value(T, r, n1, n2)
        res = _mc([StageSpec("stage 1", "round-robin", t1, n1),
                   StageSpec("stage 2", "round-robin", T - t1, n2)], pool, args, seed_offset=k)
        rows.append([f"{r:.2f}", n1, n2, _fmt(value), _fmt(res.mean, res.stderr),
                     f"{res.mean / ub:.3f}"])
        xs.append(r)
        ys.append((value, res.mean))
    _table(f"Fig 4.4  two-stage round-robin, T={T}: effect of r (n1, n2 by binary search)",
           ["r", "n1", "n2", "Eq 4.14", "Monte Carlo", "/ bound"], rows)
    if plots:
        plots.line("fig4_4_effect_of_r", "r", "E[mu(selected)]",
                   {"Eq 4.14": (xs, [y[0] for y in ys]), "Monte Carlo": (xs, [y[1] for y in ys])},
                   title=f"Fig 4.4: two-stage RR, T={T}", hline=ub)


def _figure_4_5(args, pool, plots) -> None:
    T = 100
    ub = upper_bound_expectation(T)
    rs = (0.1, 0.25, 0.4, 0.5, 0.6, 0.75, 0.9)
    firsts = (1, 2, 4)
    rows, series = [], {f"s1={s}": ([], []) for s in firsts}
    for k, r in enumerate(rs):
        t1 = round(r * T)
        row = [f"{r:.2f}"]
        for s1 in firsts:
            n1 = max(2, t1 // s1)
            n2 = planning.binary_search_max(
                lambda m, n1=n1, r=r: planning.two_stage_rr_value(T, r, n1, m),
                1, max(1, min(n1 - 1, T - t1)))
            res = _mc([StageSpec("stage 1", "round-robin", t1, n1),
                       StageSpec("stage 2", "greedy", T - t1, n2)], pool, args, True, k)
            row.append(f"{res.mean:.3f} ({res.mean / ub:.2f})")
            series[f"s1={s1}"][0].append(r)
            series[f"s1={s1}"][1].append(res.mean)
        rows.append(row)
    _table(f"Fig 4.5  two-stage RR/greedy, T={T}: effect of r for s1 tests per candidate in "
           "stage 1 (E[mu(selected)], ratio to bound)",
           ["r"] + [f"s1={s}" for s in firsts], rows)
    if plots:
        plots.line("fig4_5_greedy_effect_of_r", "r", "E[mu(selected)]", series,
                   title=f"Fig 4.5: two-stage RR/greedy, T={T}", hline=ub)


def _figure_4_6(args, pool, deadlines, figure: str, plots) -> None:
    mu0, s0, s2 = pool.prior
    names: list[str] = []
    table: dict[int, list] = {}
    for k, T in enumerate(deadlines):
        ub = upper_bound_expectation(T, mu0=mu0, sigma0_sq=s0)
        plans = strategy_plans(T, mu0, s0, s2)
        generic = [n.split(" (")[0] if not n.startswith("screening") else n for n in plans]
        names = names or generic
        cells = [T, f"{ub:.4f}"]
        for j, (plan, dynamic) in enumerate(plans.values()):
            res = _mc(plan, pool, args, dynamic, 10 * k + j, prior=(mu0, s0, s2))
            cells.append(f"{res.mean:.4f} ({(res.mean - mu0) / (ub - mu0):.3f})")
        table[T] = cells
    title = (f"Fig {figure}  E[mu(selected)] (ratio to the upper bound) over deadlines"
             + (f", f_mu = N({mu0:g}, {np.sqrt(s0):g}^2), sigma = {np.sqrt(s2):g}"
                if figure == "4.8" else ", f_mu = N(0, 1), sigma = 1"))
    _table(title, ["T", "bound"] + names, list(table.values()),
           "two-stage parameters planned by Eq 4.14's binary search; the dynamic strategies "
           "reuse them (thesis 4.3.4); screening is given the pool's parameters as the "
           "planners are")
    if plots:
        series = {}
        for j, name in enumerate(names):
            series[name] = (deadlines, [float(table[T][2 + j].split()[0]) for T in deadlines])
        series["upper bound"] = (deadlines, [float(table[T][1]) for T in deadlines])
        plots.line(f"fig{figure.replace('.', '_')}_strategies", "deadline T (tests)",
                   "E[mu(selected)]", series, title=f"Fig {figure}: strategies over deadlines")


def _replay(args, deadlines, plots) -> None:
    recorded = _recorded(args.replay, args.run)
    pool = RecordedPool.from_mapping(recorded)
    mu0, s0, s2 = pool.prior
    means = pool.population_means
    best = int(np.argmax(means))
    print(f"Replay of {args.replay}: {pool.supply} recorded candidates; each test draws one of a "
          f"candidate's recorded qualities at random; {args.reps} replications "
          f"(dynamic: {max(args.reps // 2, 2)}); seed {args.seed}")
    print(f"best recorded population mean: candidate {pool.ids[best]} = {means[best]:.4f}; "
          f"pool mu0 {mu0:.4f}, sigma0 {np.sqrt(s0):.4f}, sigma {np.sqrt(s2):.4f}")
    rows = []
    for k, T in enumerate(deadlines):
        plans = strategy_plans(T, mu0, s0, s2)
        for j, (name, (plan, dynamic)) in enumerate(plans.items()):
            plan = [StageSpec(s.name, s.guidance, s.tests, min(s.n, pool.supply)) for s in plan]
            res = simulate(plan, pool, replications=max(args.reps // 2, 2) if dynamic
                           else args.reps, seed=args.seed + 10 * k + j, prior=(mu0, s0, s2))
            picked = np.array([np.argmin(np.abs(means - v)) for v in res.selected_mu])
            top = np.bincount(picked, minlength=pool.supply).argmax()
            share = float(np.mean(picked == top))
            rows.append([T, name, _fmt(res.mean, res.stderr), f"{res.mean / means[best]:.3f}",
                         f"{pool.ids[top]} ({share:.0%})"])
    _table("Table 6.4 counterpart  strategies on the recorded results",
           ["T", "strategy", "E[mu(selected)]", "/ best recorded", "most selected"], rows)


def run_normality(args) -> int:
    recorded = _recorded(args.store, args.run)
    rows, per = normality_table(recorded, alpha=args.alpha, min_points=args.min_points)
    if not per:
        raise UsageError(f"{args.store}: no candidate has {args.min_points} or more results; "
                         "lower --min-points or test longer")
    sizes = sorted({v[0] for v in per.values()})
    _table(f"Table 6.5 counterpart  normality of {len(per)} candidates' results "
           f"({sizes[0]}..{sizes[-1]} points each), alpha = {args.alpha}",
           ["test", "threshold", "min", "avg", "max", "fails / total"],
           [[r.test, r.threshold, f"{r.minimum:.4f}", f"{r.average:.4f}", f"{r.maximum:.4f}",
             f"{r.fails}/{r.total}"] for r in rows],
           "thesis (327 candidates x 30 points): KS 0.073 / 0.199 / 0.418, 68 fail; "
           "Geary 0.0086 / 1.489 / 3.588, 77 fail")
    return 0


class _Plots:
    """PNG plots with matplotlib's Agg backend."""

    def __init__(self, folder: str):
        self.folder = Path(folder)
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UsageError(f"--plot {folder}: cannot create the folder ({exc})") from None
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        self.plt = plt
        self.written: list[Path] = []

    def _save(self, fig, name: str) -> None:
        path = self.folder / f"{name}.png"
        fig.savefig(path, dpi=100, bbox_inches="tight")
        self.plt.close(fig)
        self.written.append(path)

    def line(self, name, xlabel, ylabel, series, *, title, hline=None) -> None:
        fig, ax = self.plt.subplots(figsize=(6, 4))
        for label, (x, y) in series.items():
            ax.plot(x, y, marker="o", label=label)
        if hline is not None:
            ax.axhline(hline, color="k", linestyle="--", label="upper bound (Eq 4.7)")
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.legend(fontsize=7)
        self._save(fig, name)

    def hist(self, name, samples, *, curves, title) -> None:
        fig, ax = self.plt.subplots(figsize=(6, 4))
        for label, values in samples.items():
            ax.hist(values, bins=60, density=True, histtype="step", label=label)
        for label, (x, y) in curves.items():
            ax.plot(x, y, label=label)
        ax.set_xlabel("mu(selected)")
        ax.set_ylabel("density")
        ax.set_title(title)
        ax.legend(fontsize=7)
        self._save(fig, name)

    def close(self) -> None:
        print("\nplots: " + ", ".join(str(p) for p in self.written))
