"""Head to head: TEACHER against the tuners a vision engineer would pick instead (issue 9).

    /work/venv/bin/python bench/peers.py --budget 400 --seeds 5
    /work/venv/bin/python bench/peers.py --budgets 200,400,800 --seeds 5
    /work/venv/bin/python bench/peers.py --budget 200 --seeds 2 --only teacher,optuna-wilcoxon
    /work/venv/bin/python bench/peers.py --budgets 400,800 --first-seed 5 --seeds 5 \
        --only teacher,teacher-grow --answers more.tsv
    /work/venv/bin/python bench/peers.py --pair first.tsv more.tsv   # paired over seeds 0-9

Every contender gets the problem of ``bench/_problem.py``: table 5.1's space
(1-5 channels of σ, low, high; low <= high), the tuning scenes' tiles, Eq 5.1-5.3
with the deterministic work timer, and a budget of subtests (one candidate on
one tile; every subtest asked for is charged, cached or not).  Each is given
the seven table 6.1 candidates to start from.  Its answer is scored on every
tile of the test scenes, which no contender tunes on.

Contenders
----------
teacher           Tuner with the default TuneConfig (its default strategy and rules)
teacher-rr        the same with strategy='round-robin' (what the statistics add)
random            the seeds, then uniform random candidates, each on every tuning tile;
                  answer = best mean
optuna-wilcoxon   Optuna TPE + WilcoxonPruner: per-tile value reported at step = tile
                  index, tiles in a fresh random order per trial, a pruned trial returns
                  its mean so far (Optuna's documented use of this pruner)
optuna-sha        TPE + SuccessiveHalvingPruner: the running mean reported after each
                  tile, tiles in one fixed (per-seed) order, pruned trials raise
optuna-hyperband  TPE + HyperbandPruner, reporting as optuna-sha
smac              SMAC3 2.x AlgorithmConfigurationFacade, instances = tuning tiles,
                  deterministic, n_trials = budget (one trial = one subtest)

The Optuna contenders use ``TPESampler(multivariate=True, group=True)`` for the
conditional space (a categorical ``channels`` then ``sigma_k``, ``low_k``,
``high_k`` for k < channels; low_k is clipped to high_k).  Their answer, and
the random search's, is the best mean among candidates tested on every tuning
tile (if none was, the most-tested ones).

Columns: test = mean over seeds of the answer's test-set objective with the
95% t interval; ratio = test / best table 6.1 seed on the test set; tune = the
answer's mean on the tuning tiles it was tested on; used = subtests charged;
new = distinct (candidate, tile) pairs among them (the rest repeat a subtest
whose result, with the work timer, is already known); cands = distinct
candidates tested; pool (with --why K) = best test score among the run's top K
candidates by tuning mean, a bound on what better selection alone could get;
own s = the contender's wall time minus time spent in subtests (its own
overhead; subtests are cached across contenders, so their time is reported
apart as eval s, charged at the time each took when first run).
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench._problem import (
    DATA,
    TEST_SCENES,
    TUNE_SCENES,
    BudgetSpent,
    Ledger,
    Problem,
    build_problem,
    mean_ci,
    random_candidate,
)
from engine.cli.options import DEFAULT_EMAX, DEFAULT_Q, DEFAULT_T0
from knowledge_base.space import Params

SPLITS = {
    "2001": (TUNE_SCENES, TEST_SCENES),
    "2005": (("Art", "Books", "Dolls", "Laundry", "Moebius", "Reindeer"),
             ("tsukuba", "venus", "sawtooth", "map", "barn1", "bull", "poster", "barn2")),
}


@dataclass
class Answer:
    """What one contender handed back after one run."""

    contender: str
    budget: int
    seed: int
    text: str
    used: int
    wall: float
    inside: float        # seconds spent in Ledger.subtest (cache lookups included)
    eval_seconds: float  # evaluator seconds the subtests took when first run
    candidates: int
    tune_mean: float
    test: float = math.nan
    note: str = ""
    pool_best: float = math.nan  # best test score among the run's top candidates (--why)
    distinct: int = 0  # distinct (candidate, tile) pairs among the subtests used
    origins: str = ""
    tune_full: float = math.nan  # the answer's mean over every tuning tile
    plan: str = ""  # TEACHER: plan_summary of its run


def paired_table(answers: list[Answer], budget: int, against: str = "teacher") -> str:
    """Every contender minus ``against`` on the test set, paired by seed, 95% intervals."""
    base = {a.seed: a.test for a in answers if a.contender == against and a.budget == budget}
    if not base:
        return ""
    rows = [f"paired by seed at {budget}: contender - {against} on the test set"]
    for name in dict.fromkeys(a.contender for a in answers):
        if name == against:
            continue
        d = [a.test - base[a.seed] for a in answers
             if a.contender == name and a.budget == budget and a.seed in base]
        if len(d) < 2:
            continue
        m, h = mean_ci(d)
        wins = sum(x > 0 for x in d)
        rows.append(f"  {name:<19} {m:+.4f} ± {h:.4f}  (better in {wins} of {len(d)} seeds)")
    return "\n".join(rows)


def pair_answers(paths: list[Path], against: str) -> int:
    """``--pair``: the paired tables of answers read back from ``--answers`` TSV files (an
    answer seen twice, same contender, budget and seed, is the same deterministic run)."""
    answers: dict[tuple[str, int, int], Answer] = {}
    for path in paths:
        if not path.is_file():
            print(f"bench/peers.py: no answers file {path}; write one with --answers",
                  file=sys.stderr)
            return 2
        lines = path.read_text().splitlines()
        head = lines[0].split("\t")
        for line in lines[1:]:
            r = dict(zip(head, line.split("\t")))
            a = Answer(r["contender"], int(r["budget"]), int(r["seed"]), r["text"],
                       int(r["used"]), 0.0, 0.0, 0.0, int(r["cands"]), float(r["tune"]),
                       float(r["test"]))
            answers[(a.contender, a.budget, a.seed)] = a
    found = list(answers.values())
    for budget in sorted({a.budget for a in found}):
        seeds = sorted({a.seed for a in found if a.budget == budget and a.contender == against})
        print(f"{paths[0].parent}: {len(paths)} answer file(s), budget {budget}, "
              f"{against} on seeds {', '.join(map(str, seeds)) or 'none'}")
        print(paired_table(found, budget, against) or f"  no {against} answers at {budget}")
        print()
    return 0


class TimedLedger(Ledger):
    """A Ledger that also clocks the time a contender spends waiting for subtests."""

    def __init__(self, problem: Problem, budget: int):
        super().__init__(problem, budget)
        self.inside = 0.0
        self.refused = 0
        self.origins: dict[str, int] = {}
        self.plan = ""  # TEACHER: its stage plan and when rules 1-6 had material

    def subtest(self, params, text, tile):
        t0 = time.perf_counter()
        try:
            return super().subtest(params, text, tile)
        except BudgetSpent:
            self.refused += 1
            raise
        finally:
            self.inside += time.perf_counter() - t0


# ------------------------------------------------------------------ contenders

# Rule files or folders given with --teacher-rules, composed into every TEACHER contender.
TEACHER_RULES: list[str] = []

# Table 5.2's rules 2-6, left out (with the domain rules and the turns) for "rule 7 alone".
RULES_2_TO_6 = ("rule2_prefer_better_neighbour", "rule3_fall_back_to_incumbent",
                "rule4_widest_neighbour", "rule5_basis_transform", "rule6_follow_basis")


def run_teacher(problem: Problem, ledger: Ledger, seed: int, *, strategy: str | None,
                rules_off: tuple[str, ...] = (), without: tuple[str, ...] = (),
                knobs: dict | None = None, rules: tuple[str, ...] = ()) -> str:
    """One TEACHER run.  ``knobs`` ({"generation.NEWS_GROWTH": 2.0, ...}: rule file stem,
    constant) set constants of the rule files this run loaded (the loader executes each
    rule file afresh per run), for a variant arm measured against the default, paired."""
    from engine.run.tuning import TuneConfig, Tuner
    from knowledge_base.store import Store

    cfg = TuneConfig(budget=ledger.budget, seed=seed,
                     rules_dirs=list(TEACHER_RULES) + [str(r) for r in rules],
                     rules_off=list(rules_off),
                     **({} if strategy is None else {"strategy": strategy}))
    with tempfile.TemporaryDirectory(prefix="teacher-peers-store-") as d:
        store = Store.open(os.path.join(d, "teacher.db"))
        tuner = Tuner(cfg, ledger, store)
        if without:
            # Leave single rules out by overriding them with a rule-less attribute.
            tuner.cls = type("Ablated", (tuner.cls,), {n: None for n in without})
            tuner.rules = [r for r in tuner.rules if r.name not in without]
        for where, value in (knobs or {}).items():
            stem, name = where.rsplit(".", 1)
            mods = {sys.modules[k.__module__] for k in tuner.cls.__mro__
                    if k.__module__ in sys.modules}
            mods = [m for m in mods if Path(getattr(m, "__file__", "") or "").stem == stem]
            if not mods or not all(hasattr(m, name) for m in mods):
                raise SystemExit(f"knob {where}: no rule file {stem}.py with {name} loaded")
            for m in mods:
                setattr(m, name, value)
        out = tuner.run()
        ledger.plan = plan_summary(store, out.run)
        store.conn.close()
    ledger.origins = {k: v for k, v in out.summary["by_origin"].items()
                      if not k.startswith("seed")}
    if out.text is None:
        raise RuntimeError("TEACHER selected no candidate")
    return out.text


def plan_summary(store, run: int) -> str:
    """One line on how a TEACHER run spent its tests: each stage after the presample as
    tests/n, the test at which a candidate was first well-tested, how many were, and the
    Table 5.2 rules' firings (1-7), so a starved plan shows in the bench's own output."""
    stages = " ".join(f"{t}/{n}" for idx, _, _, t, n, _ in store.stages(run) if idx > 0)
    wt = store.firings(run, rule_prefix="raise_well_tested")
    fired = {}
    for f in store.firings(run, rule_prefix="rule"):
        fired[f.rule[:5]] = fired.get(f.rule[:5], 0) + 1
    rules = "-".join(str(fired.get(f"rule{k}", 0)) for k in range(1, 8))
    first = wt[0].tests if wt else "-"
    return f"plan {stages}; well-tested {len(wt)} from test {first}; rules {rules}"


# The space a user would give a peer: sigma, low and high on log scales (good thresholds
# lie near 1-5 of 0-255), from LOG_FLOOR where a range starts at 0.  --space uniform
# gives the peers the plain ranges instead.
SPACE = {"log": True}
LOG_FLOOR = 0.1


def _range(p) -> tuple[float, float, bool]:
    """(low, high, log) of a channel parameter as the peers are given it."""
    if SPACE["log"]:
        return max(p.low, LOG_FLOOR), p.high, True
    return p.low, p.high, False


def peer_candidate(space, rng: np.random.Generator) -> Params:
    """A random candidate in the peers' space: channel count, then each value uniform
    (log-uniform with the log space), low <= high."""
    if not SPACE["log"]:
        return random_candidate(space, rng)
    n = int(rng.integers(space.min_channels, space.max_channels + 1))
    chans = []
    for _ in range(n):
        vals = []
        for p in space.channel:
            lo, hi, _ = _range(p)
            vals.append(float(math.exp(rng.uniform(math.log(lo), math.log(hi)))))
        s, a, b = vals
        chans.append((s, min(a, b), max(a, b)))
    return space.repair(Params(tuple(chans)))


def run_random(problem: Problem, ledger: Ledger, seed: int) -> str:
    rng = np.random.default_rng(seed)
    tiles = problem.tune_tiles
    queue = [problem.space.parse(t) for t in problem.seeds.values()]
    try:
        while ledger.left > 0:
            p, text = problem.canonical(queue.pop(0) if queue else
                                        peer_candidate(problem.space, rng))
            for tile in tiles:
                if ledger.left <= 0:
                    break
                ledger.subtest(p, text, tile)
    except BudgetSpent:
        pass
    return ledger.best_tested(full=len(tiles))


def _optuna_params(space, n: int) -> Callable:
    sigma, low, high = space.channel

    def suggest(trial) -> Params:
        k = trial.suggest_categorical("channels", list(range(space.min_channels,
                                                             space.max_channels + 1)))
        chans = []
        for i in range(k):
            s = trial.suggest_float(f"sigma_{i}", *_range(sigma)[:2], log=_range(sigma)[2])
            lo = trial.suggest_float(f"low_{i}", *_range(low)[:2], log=_range(low)[2])
            hi = trial.suggest_float(f"high_{i}", *_range(high)[:2], log=_range(high)[2])
            chans.append((s, min(lo, hi), hi))
        return Params(tuple(chans))

    return suggest


def _seed_trial(space, text: str) -> dict:
    p = space.parse(text)
    out: dict = {"channels": p.n_channels}
    floor = [_range(q)[0] for q in space.channel]
    for i, (s, lo, hi) in enumerate(p.channels):
        out.update({f"sigma_{i}": max(s, floor[0]), f"low_{i}": max(lo, floor[1]),
                    f"high_{i}": max(hi, floor[2])})
    return out


def run_optuna(problem: Problem, ledger: Ledger, seed: int, *, pruner: str) -> str:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    tiles = problem.tune_tiles
    rng = np.random.default_rng(seed)
    fixed = [tiles[i] for i in rng.permutation(len(tiles))]
    index = {t: i for i, t in enumerate(tiles)}
    pr = {
        "wilcoxon": lambda: optuna.pruners.WilcoxonPruner(p_threshold=0.1),
        "sha": lambda: optuna.pruners.SuccessiveHalvingPruner(),
        "hyperband": lambda: optuna.pruners.HyperbandPruner(min_resource=1,
                                                            max_resource=len(tiles)),
    }[pruner]()
    sampler = optuna.samplers.TPESampler(seed=seed, multivariate=True, group=True)
    study = optuna.create_study(direction="maximize", sampler=sampler, pruner=pr)
    for text in problem.seeds.values():
        study.enqueue_trial(_seed_trial(problem.space, text))
    suggest = _optuna_params(problem.space, len(tiles))

    def objective(trial) -> float:
        p, text = problem.canonical(suggest(trial))
        order = [tiles[i] for i in rng.permutation(len(tiles))] if pruner == "wilcoxon" else fixed
        qs: list[float] = []
        for tile in order:
            if ledger.left <= 0:
                study.stop()
                raise optuna.TrialPruned()
            q = ledger.subtest(p, text, tile).quality
            qs.append(q)
            if pruner == "wilcoxon":
                trial.report(q, index[tile])
            else:
                trial.report(float(np.mean(qs)), len(qs) - 1)
            if trial.should_prune():
                if pruner == "wilcoxon":
                    return float(np.mean(qs))
                raise optuna.TrialPruned()
        return float(np.mean(qs))

    study.optimize(objective, n_trials=100 * ledger.budget)
    return ledger.best_tested(full=len(tiles))


def run_smac(problem: Problem, ledger: Ledger, seed: int) -> str:
    from ConfigSpace import Categorical, Configuration, ConfigurationSpace, Float, InCondition
    from smac import AlgorithmConfigurationFacade, Scenario

    logging.getLogger("smac").setLevel(logging.ERROR)
    space = problem.space
    sigma, low, high = space.channel
    cs = ConfigurationSpace(seed=seed)
    nch = Categorical("channels", [str(k) for k in range(space.min_channels,
                                                         space.max_channels + 1)])
    cs.add(nch)
    for i in range(space.max_channels):
        hps = [Float(f"{p.name}_{i}", _range(p)[:2], log=_range(p)[2])
               for p in (sigma, low, high)]
        cs.add(hps)
        if i >= space.min_channels:
            allowed = [str(k) for k in range(i + 1, space.max_channels + 1)]
            cs.add([InCondition(h, nch, allowed) for h in hps])

    def to_params(config) -> tuple[Params, str]:
        k = int(config["channels"])
        chans = tuple((config[f"sigma_{i}"], min(config[f"low_{i}"], config[f"high_{i}"]),
                       config[f"high_{i}"]) for i in range(k))
        return problem.canonical(Params(chans))

    def target(config, instance: str, seed: int = 0) -> float:
        p, text = to_params(config)
        try:
            return 1.0 - ledger.subtest(p, text, instance).quality  # SMAC minimises cost
        except BudgetSpent:
            return 1.0

    seeds = []
    for text in problem.seeds.values():
        d = _seed_trial(space, text)
        d["channels"] = str(d["channels"])
        seeds.append(Configuration(cs, values=d))
    with tempfile.TemporaryDirectory(prefix="teacher-peers-smac-") as out:
        scenario = Scenario(cs, deterministic=True, n_trials=ledger.budget,
                            instances=problem.tune_tiles,
                            instance_features={t: [float(i)] for i, t in
                                               enumerate(problem.tune_tiles)},
                            seed=seed, output_directory=Path(out))
        init = AlgorithmConfigurationFacade.get_initial_design(scenario, additional_configs=seeds)
        facade = AlgorithmConfigurationFacade(scenario, target, initial_design=init,
                                              logging_level=logging.ERROR, overwrite=True)
        incumbent = facade.optimize()
    if isinstance(incumbent, list):
        incumbent = incumbent[0]
    return to_params(incumbent)[1]


class ContenderFailed(RuntimeError):
    """A peer that gave no answer (it hung or printed none): reported, the bench goes on."""


# A crace run taking longer than this per subtest of its budget (plus a minute) is hung.
CRACE_SECONDS_PER_SUBTEST = 2.0

# crace launches a target-runner command per experiment.  Ours is a stdlib-only
# script that asks this process for the subtest over a Unix socket, so crace is
# charged through the same Ledger (and cache) as everyone else and pays only a
# bare interpreter start per subtest, not a fresh database and matcher.
CRACE_RUNNER = """#!{python}
import socket, sys
args = sys.argv[1:]
tile, kv = args[3], dict(zip(args[4::2], args[5::2]))
k = int(kv["--channels"])
chans = "/".join("{{}} {{}} {{}}".format(kv["--sigma_%d" % i], kv["--low_%d" % i], kv["--high_%d" % i])
                 for i in range(k))
s = socket.socket(socket.AF_UNIX)
s.connect({sock!r})
s.sendall((chans + "\\t" + tile + "\\n").encode())
print(s.makefile().readline().strip())
"""


def _crace_files(problem: Problem, work: Path, budget: int, seed: int) -> Path:
    space = problem.space
    sigma, low, high = space.channel
    counts = list(range(space.min_channels, space.max_channels + 1))
    lines = [f'channels "--channels " c ({",".join(map(str, counts))})']
    for i in range(space.max_channels):
        later = [str(k) for k in counts if k > i]
        cond = f' | channels in "({",".join(later)})"' if i >= space.min_channels else ""
        for p in (sigma, low, high):
            lo, hi, log = _range(p)
            kind = "r,log" if log else "r"
            lines.append(f'{p.name}_{i} "--{p.name}_{i} " {kind} ({lo}, {hi}){cond}')
    (work / "parameters.txt").write_text("\n".join(lines) + "\n")
    names = ["channels"] + [f"{p.name}_{i}" for i in range(space.max_channels)
                            for p in (sigma, low, high)]
    rows = [" ".join(names)]
    for text in problem.seeds.values():
        pt = space.parse(text)
        vals = [str(pt.n_channels)]
        for i in range(space.max_channels):
            floor = [_range(q)[0] for q in space.channel]
            vals += ([f"{max(v, f):g}" for v, f in zip(pt.channels[i], floor)]
                     if i < pt.n_channels else ["NA"] * 3)
        rows.append(" ".join(vals))
    (work / "default.txt").write_text("\n".join(rows) + "\n")
    (work / "instances.txt").write_text("\n".join(problem.tune_tiles) + "\n")
    (work / "arena").mkdir()
    scenario = work / "scenario.txt"
    scenario.write_text("\n".join([
        f'execDir = "{work / "arena"}"', f'parameterFile = "{work / "parameters.txt"}"',
        f'configurationsFile = "{work / "default.txt"}"', f'targetRunner = "{work / "runner"}"',
        f'trainInstancesFile = "{work / "instances.txt"}"', 'trainInstancesDir = ""',
        f"maxExperiments = {budget}", "deterministic = 1", f"seed = {seed + 1}", ""]))
    return scenario


def run_crace(problem: Problem, ledger: Ledger, seed: int) -> str:
    import re
    import socket
    import subprocess
    import threading

    import crace

    main = Path(crace.__file__).parent / "scripts" / "main.py"
    with tempfile.TemporaryDirectory(prefix="teacher-peers-crace-") as d:
        work = Path(d)
        sock = str(work / "subtest.sock")
        runner = work / "runner"
        runner.write_text(CRACE_RUNNER.format(python=sys.executable, sock=sock))
        runner.chmod(0o755)
        scenario = _crace_files(problem, work, ledger.budget, seed)
        server = socket.socket(socket.AF_UNIX)
        server.bind(sock)
        server.listen(4)

        def serve() -> None:
            while True:
                try:
                    conn, _ = server.accept()
                except OSError:
                    return
                with conn, conn.makefile("rw") as fh:
                    chans, tile = fh.readline().rstrip("\n").split("\t")
                    raw = tuple(tuple(float(v) for v in c.split()) for c in chans.split("/"))
                    p, text = problem.canonical(Params(tuple((s, min(lo, hi), hi)
                                                             for s, lo, hi in raw)))
                    try:
                        cost = 1.0 - ledger.subtest(p, text, tile).quality  # crace minimises
                    except BudgetSpent:
                        cost = 1.0
                    fh.write(f"{cost!r}\n")

        thread = threading.Thread(target=serve, daemon=True)
        thread.start()
        limit = CRACE_SECONDS_PER_SUBTEST * ledger.budget + 60
        try:
            out = subprocess.run([sys.executable, str(main), "--scenario", str(scenario)],
                                 capture_output=True, text=True, cwd=work, check=False,
                                 timeout=limit).stdout
        except subprocess.TimeoutExpired:
            # crace 1.4.0 was seen to stop launching experiments and spin (session 3:
            # 16 of 36 submitted experiments finished, then none for minutes)
            raise ContenderFailed(f"crace gave no answer within {limit:g} s "
                                  f"({ledger.used} subtests used); it hung") from None
        finally:
            server.close()
    found = re.findall(r"# Description of the final best configuration \d+:\s*\n(.*)", out)
    if not found:
        raise ContenderFailed("crace printed no final configuration:\n" + out[-2000:])
    kv = dict(zip(found[-1].split()[0::2], found[-1].split()[1::2]))
    k = int(kv["--channels"])
    chans = tuple((float(kv[f"--sigma_{i}"]), float(kv[f"--low_{i}"]), float(kv[f"--high_{i}"]))
                  for i in range(k))
    return problem.canonical(Params(tuple((s, min(lo, hi), hi) for s, lo, hi in chans)))[1]


CONTENDERS: dict[str, Callable[[Problem, Ledger, int], str]] = {
    "teacher": lambda pb, lg, s: run_teacher(pb, lg, s, strategy=None),
    "teacher-rr": lambda pb, lg, s: run_teacher(pb, lg, s, strategy="round-robin"),
    # ablations: Table 5.2 without the domain rules and the model rule; rule 7 alone
    # (rules 1 and 7, no domain rules, no model rule, no turns); everything but the yield
    # meta-rule (rules/turns.py; the model rule then takes every other episode)
    "teacher-t52": lambda pb, lg, s: run_teacher(pb, lg, s, strategy=None,
                                                 rules_off=("domain", "model_proposals")),
    "teacher-rule7": lambda pb, lg, s: run_teacher(
        pb, lg, s, strategy=None, rules_off=("domain", "turns", "model_proposals"),
        without=RULES_2_TO_6),
    "teacher-noturns": lambda pb, lg, s: run_teacher(pb, lg, s, strategy=None,
                                                     rules_off=("turns",)),
    # variants of this session (issue 12), each one change against the default
    "teacher-nocut": lambda pb, lg, s: run_teacher(pb, lg, s, strategy=None,
                                                   without=("judge_cut_child",)),
    "teacher-grow": lambda pb, lg, s: run_teacher(
        pb, lg, s, strategy=None, knobs={"generation.NEWS_GROWTH": 2.0}),
    "teacher-log": lambda pb, lg, s: run_teacher(
        pb, lg, s, strategy=None,
        knobs={"generation.LOG_STEPS": ("sigma", "low", "high")}),
    # session 5: rule 3 judges only C_ref's well-tested neighbours
    "teacher-r3wt": lambda pb, lg, s: run_teacher(
        pb, lg, s, strategy=None, knobs={"generation.RULE3_NEIGHBOURS": "well-tested"}),
    # session 6: "well-tested" read on the blocked model's residual (score and residual
    # variance, image effects removed) instead of the raw sample mean and variance
    "teacher-wtres": lambda pb, lg, s: run_teacher(
        pb, lg, s, strategy=None, knobs={"well_tested.READING": "residual"}),
    # session 7: rule 7's steps relative (log scale) for the thresholds only
    "teacher-logth": lambda pb, lg, s: run_teacher(
        pb, lg, s, strategy=None, knobs={"generation.LOG_STEPS": ("low", "high")}),
    # session 7: rule 5 takes losing transforms backwards only when they are moves
    "teacher-norevs": lambda pb, lg, s: run_teacher(
        pb, lg, s, strategy=None, knobs={"generation.REVERSE_STRUCTURAL": False}),
    # session 4: without prune and re-tune (rules/prune.py, built in since it paid)
    "teacher-noprune": lambda pb, lg, s: run_teacher(pb, lg, s, strategy=None,
                                                     rules_off=("prune",)),
    # session 8: rule 7's directions lean the way the run's known transforms say each
    # parameter pays; sweeps (one parameter moved alike in every channel); both.  Default
    # since session 10 (with the model rule), so these arms say what they were measured
    # as: variants of the session 9 default (no model rule, LEAN False, SWEEP_SHARE 0).
    "teacher-lean": lambda pb, lg, s: run_teacher(
        pb, lg, s, strategy=None, rules_off=("model_proposals",),
        knobs={"generation.LEAN": True, "generation.SWEEP_SHARE": 0.0}),
    "teacher-sweep": lambda pb, lg, s: run_teacher(
        pb, lg, s, strategy=None, rules_off=("model_proposals",),
        knobs={"generation.LEAN": False, "generation.SWEEP_SHARE": 0.2}),
    "teacher-leansweep": lambda pb, lg, s: run_teacher(
        pb, lg, s, strategy=None, rules_off=("model_proposals",)),
    # session 8: turns go to the rules whose children stand in the top third, not to the
    # ones whose children beat their parent
    "teacher-top": lambda pb, lg, s: run_teacher(
        pb, lg, s, strategy=None, knobs={"turns.MEASURE": "top"}),
    # session 8: the lean learnt from every child with two tiles in common with its parent
    # (with sweeps, without the model rule, as measured)
    "teacher-leansweep-ch": lambda pb, lg, s: run_teacher(
        pb, lg, s, strategy=None, rules_off=("model_proposals",),
        knobs={"generation.LEAN": "children"}),
    # session 9: the model rule (rules/model_proposals.py, a Parzen model; then a user's
    # rule file) competing for turns by its yield, without rule 7's lean and sweeps
    "teacher-model": lambda pb, lg, s: run_teacher(
        pb, lg, s, strategy=None,
        knobs={"generation.LEAN": False, "generation.SWEEP_SHARE": 0.0}),
    # session 9: rule 3 judges C_ref's tested children (the default since ecfe8da);
    # teacher-r3radius: every tested candidate within the radius, as before
    "teacher-r3ch": lambda pb, lg, s: run_teacher(
        pb, lg, s, strategy=None, knobs={"generation.RULE3_NEIGHBOURS": "children"}),
    "teacher-r3radius": lambda pb, lg, s: run_teacher(
        pb, lg, s, strategy=None, knobs={"generation.RULE3_NEIGHBOURS": "tested"}),
    # session 9: leansweep with the lean learnt per channel place (finest, next, ...)
    # (without the model rule, as measured)
    "teacher-leansweep-pc": lambda pb, lg, s: run_teacher(
        pb, lg, s, strategy=None, rules_off=("model_proposals",),
        knobs={"generation.LEAN": "channel"}),
    # session 10: the default of session 9 (ecfe8da..4a1fe61): no model rule, rule 7
    # symmetric and without sweeps (teacher-leansweep is today's default without the
    # model rule, teacher-model today's default without the lean and the sweeps)
    "teacher-s9": lambda pb, lg, s: run_teacher(
        pb, lg, s, strategy=None, rules_off=("model_proposals",),
        knobs={"generation.LEAN": False, "generation.SWEEP_SHARE": 0.0}),
    "teacher-pooled": lambda pb, lg, s: run_teacher(
        pb, lg, s, strategy=None, knobs={"turns.PRIOR": "pooled"}),
    "teacher-grow-pooled": lambda pb, lg, s: run_teacher(
        pb, lg, s, strategy=None,
        knobs={"generation.NEWS_GROWTH": 2.0, "turns.PRIOR": "pooled"}),
    "random": run_random,
    "optuna-wilcoxon": lambda pb, lg, s: run_optuna(pb, lg, s, pruner="wilcoxon"),
    "optuna-sha": lambda pb, lg, s: run_optuna(pb, lg, s, pruner="sha"),
    "optuna-hyperband": lambda pb, lg, s: run_optuna(pb, lg, s, pruner="hyperband"),
    "smac": run_smac,
    "crace": run_crace,
}
DEFAULT_CONTENDERS = ("teacher", "teacher-rr", "random", "optuna-wilcoxon", "optuna-sha",
                      "optuna-hyperband", "smac", "crace")


def pool_best(problem: Problem, ledger: Ledger, top: int) -> float:
    """Best test-set score among the ``top`` candidates by tuning mean (with >= 3 tiles).

    Against the answer's own test score this splits a gap in two: a pool whose
    best is no better than a rival's answer lacks proposals; a pool holding
    a better candidate than its answer lost it in allocation or selection.
    """
    pool = {t: np.mean(list(q.values())) for t, q in ledger.log.items() if len(q) >= 3}
    ranked = sorted(pool, key=pool.get, reverse=True)[:top]
    return max((problem.test_score(t) for t in ranked), default=math.nan)


def run_one(problem: Problem, name: str, budget: int, seed: int, *, why: int = 0) -> Answer:
    ledger = TimedLedger(problem, budget)
    t0 = time.perf_counter()
    note = ""
    try:
        text = CONTENDERS[name](problem, ledger, seed)
    except ImportError as exc:
        raise SystemExit(
            f"{name}: {exc}; install the bench extra: pip install -e '.[bench]'") from None
    wall = time.perf_counter() - t0
    if ledger.refused:
        note = f"asked {ledger.refused} subtests past the budget"
    p = problem.space.parse(text)
    text = problem.space.format(p)
    seen = ledger.log.get(text, {})
    a = Answer(name, budget, seed, text, ledger.used, wall, ledger.inside, ledger.eval_seconds,
               len(ledger.log), float(np.mean(list(seen.values()))) if seen else math.nan,
               problem.test_score(text), note)
    a.distinct = sum(len(q) for q in ledger.log.values())
    a.tune_full = problem.tune_score(text)
    a.origins = ", ".join(f"{k} {v}" for k, v in sorted(ledger.origins.items()))
    a.plan = ledger.plan
    if why:
        a.pool_best = max(pool_best(problem, ledger, why), a.test)
    return a


# ---------------------------------------------------------------------- report


def table(answers: list[Answer], budget: int, baseline: float, picked: float = math.nan,
          tune_baseline: float = math.nan) -> str:
    """Per contender: test mean with its 95% interval, ratio to the best seed on the test
    set (``baseline``) and to the test score of the seed best on the tuning scenes
    (``picked``: the seed a user would have chosen), and tune-ratio = the answer's mean over
    every tuning tile / the best seed's."""
    rows = [f"budget {budget} subtests",
            (f"{'contender':<17} {'test (95% CI)':>20} {'ratio':>6} {'r-pick':>6} "
             f"{'r-tune':>6} {'tune':>7} {'used':>5} "
             f"{'new':>5} {'cands':>6} {'own s':>7} {'eval s':>7} {'pool':>7}")]
    names = list(dict.fromkeys(a.contender for a in answers))
    for name in names:
        mine = [a for a in answers if a.contender == name and a.budget == budget]
        if not mine:
            continue
        m, h = mean_ci([a.test for a in mine])
        ci = f"{m:.4f} ± {h:.4f}" if math.isfinite(h) else f"{m:.4f}"
        own = np.mean([a.wall - a.inside for a in mine])
        ev = np.mean([a.eval_seconds for a in mine])
        tune_full = np.mean([a.tune_full for a in mine])
        rows.append(f"{name:<17} {ci:>20} {m / baseline:>6.3f} {m / picked:>6.3f} "
                    f"{tune_full / tune_baseline:>6.3f} "
                    f"{np.mean([a.tune_mean for a in mine]):>7.4f} "
                    f"{np.mean([a.used for a in mine]):>5.0f} "
                    f"{np.mean([a.distinct for a in mine]):>5.0f} "
                    f"{np.mean([a.candidates for a in mine]):>6.1f} {own:>7.2f} {ev:>7.2f} "
                    f"{np.mean([a.pool_best for a in mine]):>7.4f}")
        notes = {a.note for a in mine if a.note}
        notes |= {f"generated: {a.origins}" for a in mine if a.origins}
        for n in notes:
            rows.append(f"  note: {n}")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--budget", type=int, default=None, help="one budget in subtests")
    ap.add_argument("--budgets", default=None, help="comma-separated budgets, e.g. 200,400,800")
    ap.add_argument("--seeds", type=int, default=5, help="seeds per contender and budget")
    ap.add_argument("--first-seed", type=int, default=0, metavar="S",
                    help="seeds S..S+seeds-1 (default 0)")
    ap.add_argument("--only", default=None, help="comma-separated contenders "
                    f"(default: {','.join(DEFAULT_CONTENDERS)})")
    ap.add_argument("--data", type=Path, default=DATA, help=f"scene folders (default {DATA})")
    ap.add_argument("--split", choices=sorted(SPLITS), default="2001",
                    help="tuning/test scenes: 2001 (tsukuba, venus, sawtooth, map / barn1, "
                         "bull, poster, barn2) or 2005 (tune on the 2005 scenes, test on "
                         "every 2001 scene)")
    ap.add_argument("--tune", default=None, help="tuning scenes (overrides --split)")
    ap.add_argument("--test", default=None, help="test scenes (overrides --split)")
    ap.add_argument("--t0", type=float, default=DEFAULT_T0 * 1e3, metavar="MS",
                    help=f"objective's time limit t0 in ms (default {DEFAULT_T0 * 1e3:g})")
    ap.add_argument("--q", type=float, default=DEFAULT_Q, metavar="PER_S",
                    help=f"objective's time penalty rate q in 1/s (default {DEFAULT_Q:g})")
    ap.add_argument("--emax", type=float, default=DEFAULT_EMAX, metavar="PX",
                    help=f"objective's error limit e_max in px (default {DEFAULT_EMAX:g})")
    ap.add_argument("--space", choices=("log", "uniform"), default="log",
                    help="the peers' space: sigma, low, high on log scales (default, what a "
                         "user would give them) or uniform over the ranges")
    ap.add_argument("--tiles", type=int, default=None,
                    help="keep this many tiles of each scene set, spread evenly (default all)")
    ap.add_argument("--smac-max", type=int, default=200, metavar="B",
                    help="run smac only at budgets up to B (default 200: SMAC's own loop "
                         "costs about a second per subtest here)")
    ap.add_argument("--why", type=int, default=0, metavar="K",
                    help="also score each run's top K candidates (by tuning mean) on the test "
                         "set: column pool = the best of them (proposals vs allocation)")
    ap.add_argument("--tile-size", type=int, default=None, metavar="PX",
                    help="side of a tile in pixels (default the product's, 128)")
    ap.add_argument("--answers", type=Path, default=None, help="write every answer here (TSV)")
    ap.add_argument("--teacher-rules", action="append", default=[], metavar="PATH",
                    help="also load this rule file or folder into the TEACHER contenders "
                         "(as teacher tune --rules), e.g. docs/examples/rules/sharp_finest.py")
    ap.add_argument("--pair", nargs="+", type=Path, default=None, metavar="TSV",
                    help="run nothing: pair the answers of earlier --answers files by "
                         "(budget, seed) against --against and print the paired tables "
                         "(seeds from several runs combine, e.g. 0-4 and 5-9)")
    ap.add_argument("--against", default="teacher", help="the arm --pair compares with")
    args = ap.parse_args(argv)
    if args.pair:
        return pair_answers(args.pair, args.against)
    TEACHER_RULES[:] = [str(Path(r).resolve()) for r in args.teacher_rules]
    budgets = ([int(b) for b in args.budgets.split(",")] if args.budgets
               else [args.budget or 400])
    names = args.only.split(",") if args.only else list(DEFAULT_CONTENDERS)
    unknown = set(names) - set(CONTENDERS)
    if unknown:
        ap.error(f"unknown contender(s) {sorted(unknown)}; choose from {', '.join(CONTENDERS)}")

    SPACE["log"] = args.space == "log"
    tune_scenes, test_scenes = SPLITS[args.split]
    problem = build_problem(data=args.data,
                            tune_scenes=args.tune.split(",") if args.tune else tune_scenes,
                            test_scenes=args.test.split(",") if args.test else test_scenes,
                            tiles=args.tiles, t0=args.t0 / 1e3, q=args.q, e_max=args.emax,
                            **({"tile_size": args.tile_size} if args.tile_size else {}))
    seeds_test = {n: problem.test_score(t) for n, t in problem.seeds.items()}
    seeds_tune = {n: problem.tune_score(t) for n, t in problem.seeds.items()}
    best_seed = max(seeds_test, key=seeds_test.get)
    baseline = seeds_test[best_seed]
    pick = max(seeds_tune, key=seeds_tune.get)
    picked = seeds_test[pick]
    tune_baseline = seeds_tune[pick]
    print(f"problem: {problem.space.name}, 1-{problem.space.max_channels} channels of "
          f"sigma-low-high; objective Eq 5.1-5.3, t0 {problem.tune.objective.t0 * 1e3:g} ms, "
          f"q {problem.tune.objective.q:g}/s, e_max {problem.tune.objective.e_max:g} px, "
          "time = work count")
    print(f"tuning: {len(problem.tune_tiles)} tiles of {', '.join(problem.tune_scenes)}; "
          f"test: {len(problem.test_tiles)} tiles of {', '.join(problem.test_scenes)}")
    print(f"contenders: {', '.join(names)}; budgets {budgets}; seeds {args.first_seed}.."
          f"{args.first_seed + args.seeds - 1}")
    print(f"peers' space: {args.space}" + (f" (sigma, low, high log-uniform from {LOG_FLOOR})"
                                             if SPACE["log"] else ""))
    print("table 6.1 seeds on the test set: "
          + ", ".join(f"{n} {v:.4f}" for n, v in seeds_test.items())
          + f"; baseline = {best_seed}")
    print("table 6.1 seeds on the tuning set: "
          + ", ".join(f"{n} {v:.4f}" for n, v in seeds_tune.items())
          + f"; best there = {pick} (r-pick: test / its test score {picked:.4f})")
    sys.stdout.flush()

    answers: list[Answer] = []
    for budget in budgets:
        for name in names:
            if name == "smac" and budget > args.smac_max:
                print(f"  smac              B={budget:<4} skipped: above --smac-max "
                      f"{args.smac_max}", flush=True)
                continue
            for seed in range(args.first_seed, args.first_seed + args.seeds):
                try:
                    a = run_one(problem, name, budget, seed, why=args.why)
                except ContenderFailed as exc:
                    print(f"  {name:<17} B={budget:<4} seed {seed}: no answer: "
                          f"{str(exc).splitlines()[0]}", flush=True)
                    continue
                answers.append(a)
                print(f"  {name:<17} B={budget:<4} seed {seed}: test {a.test:.4f} "
                      f"tune {a.tune_mean:.4f} used {a.used} new {a.distinct} cands {a.candidates} "
                      f"wall {a.wall:.1f}s pool {a.pool_best:.4f}  {a.text}", flush=True)
                if a.plan:
                    print(f"    {a.plan}", flush=True)
        print()
        print(table(answers, budget, baseline, picked, tune_baseline))
        print(paired_table(answers, budget))
        print(flush=True)
    if args.answers:
        with open(args.answers, "w") as fh:
            fh.write("contender\tbudget\tseed\ttest\ttune\ttune_full\tused\tnew\tcands\twall\t"
                     "inside\teval\tpool\ttext\n")
            for a in answers:
                fh.write(f"{a.contender}\t{a.budget}\t{a.seed}\t{a.test:.6f}\t{a.tune_mean:.6f}\t"
                         f"{a.tune_full:.6f}\t"
                         f"{a.used}\t{a.distinct}\t{a.candidates}\t{a.wall:.3f}\t"
                         f"{a.inside:.3f}\t{a.eval_seconds:.3f}\t{a.pool_best:.6f}\t{a.text}\n")
    for budget in budgets[:-1] if len(budgets) > 1 else []:
        print(table(answers, budget, baseline, picked, tune_baseline))
        print(paired_table(answers, budget))
        print()
    print(f"subtest cache: tuning {problem.tune_cache.misses} run, {problem.tune_cache.hits} "
          f"reused; test {problem.test_cache.misses} run, {problem.test_cache.hits} reused")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
