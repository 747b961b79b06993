"""Pictures of a tile, plots of a run, the HTML report (in headless Chromium), teacher compare."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from engine.algorithms.analytic import AnalyticEvaluator
from engine.algorithms.registry import stereo_space
from engine.algorithms.stereo import DatabaseSpec, StereoEvaluator
from engine.cli import main
from engine.report import plots
from engine.report.html import write_html_report
from engine.report.pictures import DPI, PANEL_INCHES, tile_pictures
from engine.run.tuning import TuneConfig, Tuner
from knowledge_base.store import Store

CHROMIUM = "/usr/bin/chromium"


@pytest.fixture(scope="module")
def stereo():
    return StereoEvaluator(DatabaseSpec(None, limit=2))


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    store = Store.open(tmp_path_factory.mktemp("run") / "teacher.db")
    outcome = Tuner(TuneConfig(budget=70, seed=2), AnalyticEvaluator(stereo_space()), store).run()
    yield store, outcome.run
    store.close()


def _pixels(path: Path) -> np.ndarray:
    assert path.is_file() and path.stat().st_size > 5000
    return mpimg.imread(path)


def _not_blank(img: np.ndarray) -> None:
    assert float(img[..., :3].std()) > 0.01


def test_tile_pictures_of_two_candidates_side_by_side(stereo, tmp_path):
    tile = stereo.images()[0]
    a = ("seed5", stereo.space.parse("seed5"))
    b = ("C9 0.6-2.0-5.0", stereo.space.parse("0.6-2.0-5.0"))
    pair, edges, matches = tile_pictures(stereo, tile, [a, b], tmp_path)
    assert pair.name.endswith("_pair.png") and tile.split("@")[0] in pair.name
    # Edge maps: one row per channel of the deeper candidate, left and right per candidate.
    img = _pixels(edges)
    assert img.shape[:2] == (int((3 * PANEL_INCHES + 0.6) * DPI), int(4 * PANEL_INCHES * DPI))
    _not_blank(img)
    img = _pixels(matches)
    assert img.shape[:2] == (int((2 * PANEL_INCHES + 0.6) * DPI),
                             int((3 * PANEL_INCHES + 2.4) * DPI))
    _not_blank(img)
    img = _pixels(pair)
    assert img.shape[:2] == (int((PANEL_INCHES + 0.5) * DPI), int(3 * PANEL_INCHES * DPI))
    _not_blank(img)


def test_picture_command_writes_the_set(stereo, tmp_path, capsys):
    tile = stereo.images()[1]
    assert main(["picture", "seed5", "--vs", "seed2", "--tile", tile, "--tiles", "2",
                 "--out", str(tmp_path)]) == 0
    written = capsys.readouterr().out.split()
    assert len(written) == 3 and all(Path(p).is_file() for p in written)


def test_picture_command_refuses_an_unknown_tile(tmp_path, capsys):
    assert main(["picture", "seed5", "--tile", "nowhere@0,0", "--tiles", "2",
                 "--out", str(tmp_path)]) == 2
    assert "no tile" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["progress", "budget", "penalty", "distribution"])
def test_run_plots_are_written_and_not_blank(run, tmp_path, name):
    store, r = run
    path = tmp_path / f"{name}.png"
    if name == "progress":
        plots.plot_progress(store, r, path)
    elif name == "budget":
        plots.plot_budget(store, r, path)
    elif name == "penalty":
        plots.plot_penalty(0.010, 300.0, path, times=[0.005, 0.012], labels=["C1", "C2"])
    else:
        plots.plot_distribution(store, r, path)
    img = _pixels(path)
    width = plots.SIZE[0] * (1.5 if name == "distribution" else 1)
    assert img.shape[1] == int(width * plots.DPI)
    _not_blank(img)


def test_strategy_plot_orders_single_stage_below_two_stage(tmp_path):
    curves = plots.strategy_curves(deadlines=(20, 40), replications=300, r=0.75)
    assert set(curves) == {"single-stage round-robin", "two-stage round-robin",
                           "two-stage RR/greedy", "two-stage RR/minimum-risk"}
    # Fig 4.6: two stages beat one at every deadline.
    for k in range(2):
        assert curves["two-stage round-robin"][k] > curves["single-stage round-robin"][k]
    path = plots.plot_strategies(tmp_path / "s.png", deadlines=(20, 40), replications=100,
                                 r=0.75)
    _not_blank(_pixels(path))


@pytest.fixture(scope="module")
def page(run, stereo, tmp_path_factory):
    store, r = run
    out = tmp_path_factory.mktemp("html")
    return write_html_report(out, store, r, evaluator=stereo, strategy_deadlines=(20, 40),
                             strategy_replications=100, strategy_r=0.75)


def test_html_report_is_self_contained(page):
    text = page.read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>")
    # 8 plots (progress, budget, penalty, distribution, strategies, slices, importance,
    # channels) and 3 pictures
    assert text.count('src="data:image/png;base64,') == 11
    assert "src=\"http" not in text and "src=\"file" not in text
    assert "Best candidates against the best seed" in text
    assert text.count('<table class="sortable">') == 4 and "<pre>" not in text


@pytest.mark.skipif(not Path(CHROMIUM).exists(),
                    reason=f"{CHROMIUM} is absent (Debian package chromium)")
def test_html_report_renders_in_headless_chromium(page, tmp_path):
    shot = tmp_path / "page.png"
    proc = subprocess.run(
        [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}", "--window-size=1200,1600",
         "--enable-logging=stderr", f"--screenshot={shot}", page.as_uri()],
        capture_output=True, text=True, timeout=90, check=False,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "Uncaught" not in proc.stderr
    img = _pixels(shot)
    assert img.shape[:2] == (1600, 1200)
    _not_blank(img)


@pytest.mark.skipif(not Path(CHROMIUM).exists(),
                    reason=f"{CHROMIUM} is absent (Debian package chromium)")
def test_html_report_dom_has_tables_and_the_full_selected_parameters(page, run, tmp_path):
    from engine.report.summary import run_report

    store, r = run
    rep = run_report(store, r)
    proc = subprocess.run(
        [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}", "--dump-dom",
         page.as_uri()],
        capture_output=True, text=True, timeout=90, check=False,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    dom = proc.stdout
    assert dom.count("<table") >= 5  # four sortable tables and the by-name table
    assert f"<code class=\"params\">{rep['selected']}</code>" in dom
    for r_ in rep["top"]:
        assert f">{r_['text']}</td>" in dom  # every parameter string whole in a cell
    for ch in rep["params"]["channels"]:
        assert f"<td>{ch['sigma']}</td>" in dom


def test_compare_prints_per_tile_differences_and_paired_tests(capsys):
    assert main(["compare", "seed5", "seed2", "--tiles", "3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["a"] == "seed5" and out["pairs"] == 3 and len(out["per_tile"]) == 3
    d = [t["a"] - t["b"] for t in out["per_tile"]]
    assert out["mean_difference"] == pytest.approx(float(np.mean(d)))
    assert out["t_p"] is None or 0 <= out["t_p"] <= 1
    assert out["wilcoxon_p"] is None or 0 <= out["wilcoxon_p"] <= 1


def test_compare_table_names_both_and_the_tests(capsys):
    assert main(["compare", "seed5", "seed2", "--tiles", "2"]) == 0
    out = capsys.readouterr().out
    assert "A = seed5" in out and "B = seed2" in out
    assert "paired t-test" in out and "Wilcoxon" in out
