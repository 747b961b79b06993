"""A user's algorithm end to end: integer, log-scale and categorical parameters and a
minimised cost, through the Python API and the command line; `teacher best`; the
score model and the report's comparisons at any scale and sign of the values."""

from __future__ import annotations

import io
import json
import math
import textwrap

import numpy as np
import pytest
from rich.console import Console

from engine import tune
from engine.cli import main
from engine.report.summary import print_report, relative_gain, run_report
from engine.statistics.blocked import fit_additive
from knowledge_base.store import Store

BOWL = textwrap.dedent('''
    import math

    direction = "minimize"
    parameters = [
        {"name": "x", "low": -2.0, "high": 2.0},
        {"name": "k", "low": 1, "high": 9, "integer": True},
        {"name": "lr", "low": 1e-5, "high": 1e-1, "log": True},
        {"name": "kind", "choices": ["a", "b", "c"]},
    ]
    images = [str(i) for i in range(8)]


    def evaluate(params, image):
        assert isinstance(params["k"], int) and params["kind"] in ("a", "b", "c")
        assert 1e-5 <= params["lr"] <= 1e-1
        shift = (int(image) % 4) * 0.01
        cost = (params["x"] - 0.7 - shift) ** 2 + 0.05 * (params["k"] - 3) ** 2
        cost += 0.3 * (math.log10(params["lr"]) + 3) ** 2
        return cost + (0.0 if params["kind"] == "b" else 0.2)
''')


def _cost(params, image):
    ns: dict = {}
    exec(BOWL, ns)  # noqa: S102 - the same bowl as the CLI's file
    return ns["evaluate"](params, image)


SPACE = {"x": (-2.0, 2.0), "k": (1, 9), "lr": {"low": 1e-5, "high": 1e-1, "log": True},
         "kind": ["a", "b", "c"]}


def _text(rep, width=80) -> str:
    console = Console(file=io.StringIO(), width=width, force_terminal=True, color_system=None,
                      record=True)
    print_report(console, rep)
    return console.export_text()


def _no_absurd_ratio(rep) -> None:
    text = _text(rep)
    assert "selected/seed" not in text
    for pct in [w for w in text.split() if w.endswith("%") and w[:-1].lstrip("+-").replace(
            ".", "", 1).isdigit()]:
        assert -100.0 <= float(pct[:-1]) <= 1000.0, pct
    for r in rep["versus_seed"]:
        assert math.isfinite(r["gain"])


def test_python_api_tunes_a_minimised_cost(tmp_path):
    result = tune(_cost, SPACE, images=[str(i) for i in range(8)], budget=90,
                  direction="minimize", store=tmp_path / "api.db")
    assert set(result.params) == {"x", "k", "lr", "kind"}
    assert isinstance(result.params["k"], int) and result.params["kind"] in ("a", "b", "c")
    # A cost: positive, and the interval holds the score.
    assert result.score > 0
    assert result.interval[0] <= result.score <= result.interval[1]
    with Store.open(tmp_path / "api.db", create=False) as store:
        rep = run_report(store, result.run)
        seed_cost = -rep["best_seed"]["score"]
        assert result.score <= seed_cost  # it found no worse than where it started
        assert rep["direction"] == "minimize"
        assert math.isnan(rep["relative_gain_over_seed"])  # no ratio of costs
        _no_absurd_ratio(rep)
        text = _text(rep)
        assert f"cost {format(result.score, '.4g')} " in text


def test_cli_tunes_the_same_cost_and_best_writes_loadable_json(tmp_path, capsys, monkeypatch):
    (tmp_path / "bowl.py").write_text(BOWL)
    monkeypatch.chdir(tmp_path)
    db = str(tmp_path / "cli.db")
    assert main(["tune", "--evaluator", "bowl.py", "--budget", "90", "--store", db,
                 "--workers", "0", "--quiet"]) == 0
    capsys.readouterr()
    assert main(["best", "--store", db]) == 0
    params = json.loads(capsys.readouterr().out)
    assert set(params) == {"x", "k", "lr", "kind"}
    assert isinstance(params["k"], int) and isinstance(params["x"], float)
    assert params["kind"] in ("a", "b", "c") and 1e-5 <= params["lr"] <= 1e-1
    assert _cost(params, "0") >= 0
    out = tmp_path / "best.yaml"
    assert main(["best", "--yaml", "--output", str(out), "--store", db]) == 0
    lines = dict(line.split(": ", 1) for line in out.read_text().splitlines())
    assert lines["kind"].strip('"') == params["kind"] and int(lines["k"]) == params["k"]
    assert main(["show", "--json", "--store", db]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["params"] == params and rep["direction"] == "minimize"


def test_best_of_a_stereo_run_has_channels_by_name(tmp_path, capsys):
    from engine.algorithms.analytic import AnalyticEvaluator
    from engine.algorithms.registry import stereo_space

    ev = AnalyticEvaluator(stereo_space())
    result = tune(ev, budget=60, store=tmp_path / "s.db")
    assert main(["best", str(result.run), "--store", str(tmp_path / "s.db")]) == 0
    params = json.loads(capsys.readouterr().out)
    assert params == result.params
    assert all(set(ch) == {"sigma", "low", "high"} for ch in params["channels"])


# ------------------------------------------------------- the score at any scale

def _design(seed=0):
    rng = np.random.default_rng(seed)
    cand = np.repeat(np.arange(6), 5)
    image = np.concatenate([np.arange(5) + k % 3 for k in range(6)])
    true_mu = np.linspace(1.0, 2.0, 6)
    beta = rng.normal(0, 0.5, 8)
    q = true_mu[cand] + beta[image] + rng.normal(0, 0.05, cand.size)
    return cand, image, q


@pytest.mark.parametrize("scale,shift", [(1e-6, 0.0), (1.0, -50.0), (1e4, 3.0)])
def test_score_model_is_equivariant_to_scale_and_sign(scale, shift):
    cand, image, q = _design()
    mu, _ = fit_additive(cand, image, q, n_cand=6, n_image=8, rounds=60)
    mu2, _ = fit_additive(cand, image, scale * q + shift, n_cand=6, n_image=8, rounds=60)
    assert mu2 == pytest.approx(scale * mu + shift, rel=1e-9, abs=1e-12 * max(scale, 1))
    # Negated values (a minimised cost) rank in reverse.
    mu3, _ = fit_additive(cand, image, -q, n_cand=6, n_image=8, rounds=60)
    assert list(np.argsort(mu3)) == list(np.argsort(-mu))


def test_score_model_of_constant_qualities_is_that_constant():
    cand, image, _ = _design()
    mu, beta = fit_additive(cand, image, np.full(cand.size, 0.25), n_cand=6, n_image=8)
    assert mu == pytest.approx(np.full(6, 0.25)) and np.allclose(beta[:7], 0)


@pytest.mark.parametrize("score,seed,expected", [
    (0.07, 0.05, 0.4),           # ordinary qualities: a ratio
    (0.0009, -0.00731, None),    # the toy bowl's case: a seed score below zero
    (0.0009, 1e-7, None),        # a seed next to zero: no ratio
    (0.3, 0.3, 0.0),             # constant
])
def test_relative_gain_only_where_a_ratio_means_something(score, seed, expected):
    got = relative_gain(score, seed)
    if expected is None:
        assert math.isnan(got)
    else:
        assert got == pytest.approx(expected)
    assert math.isnan(relative_gain(score, seed, "maximize"))
    assert math.isnan(relative_gain(-score, -seed, "minimize"))


@pytest.mark.parametrize("level", ["tiny", "constant", "negative"])
def test_runs_at_any_scale_report_no_absurd_ratio(tmp_path, level):
    def value(params, image):
        base = {"tiny": 0.001 * math.exp(-(params["x"] - 0.3) ** 2 / 0.05),
                "constant": 0.5,
                "negative": -100.0 - 10 * (params["x"] - 0.3) ** 2}[level]
        return base * (1.0 + 0.1 * (int(image) % 3)) if level != "constant" else base

    direction = "maximize" if level == "negative" else None
    result = tune(value, {"x": (0.0, 1.0)}, images=[str(i) for i in range(6)], budget=60,
                  direction=direction, store=tmp_path / f"{level}.db")
    with Store.open(tmp_path / f"{level}.db", create=False) as store:
        rep = run_report(store, result.run)
    _no_absurd_ratio(rep)
    assert math.isfinite(result.score)
    if level == "constant":
        assert result.score == pytest.approx(0.5)
    if level == "negative":
        assert result.score < -99 and abs(result.params["x"] - 0.3) < 0.35


def test_plots_of_a_user_run_have_parameters_and_no_stereo_penalty(tmp_path, capsys):
    from engine import plots

    def value(params, image):
        return 1.0 - (params["x"] - 0.5) ** 2 + 0.0 * params["y"] + 0.01 * int(image)

    db = tmp_path / "p.db"
    result = tune(value, {"x": (0.0, 1.0), "y": (0.0, 1.0)}, images=["0", "1", "2"],
                  budget=60, store=db)
    assert main(["plots", str(result.run), "--store", str(db), "--out", str(tmp_path / "out"),
                 "--replications", "20"]) == 0
    written = capsys.readouterr().out.split()
    names = {p.rsplit("_", 1)[-1] for p in written}
    assert "penalty.png" not in names and "channels.png" not in names
    assert {"progress.png", "slices.png", "importance.png", "strategies.png"} <= names
    with Store.open(db, create=False) as store:
        imp = plots.parameter_importance(store, result.run)
        assert imp["x"] > imp["y"]
        assert all(0.0 <= v <= 1.0 + 1e-9 for v in imp.values())
        budget = store.run(result.run).config["budget"]
        assert plots.strategy_deadlines_for(store, result.run) == (15, 30, 60, 120)
        assert budget == 60
