"""Fuzzed meta.json files and option values against the bad-input contract.

Hypothesis builds scene descriptions (meta.json of any JSON shape, types,
nesting and numbers, NaN and infinities included) and `teacher tune` option
values (negative, huge, NaN, infinite, text).  Each is read by the functions
the command line calls, in this process: either it is accepted and every
value is in its domain, or it is refused with a TeacherError of one line that
names the thing (exit status 1 or 2, no other exception).  A few of the
generated cases also go through the real command line, for the exit status,
the single line on stderr and the unchanged store.
"""

from __future__ import annotations

import json
import math
import os
import sqlite3
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from engine.cli import build_parser
from engine.cli.options import objective_from_args
from engine.cli.tune import config_from_args
from knowledge_base.errors import TeacherError
from stereo import StereoInputError, synthetic
from stereo.database import load_scene

REPO = Path(__file__).resolve().parents[2]
FILES = {"left": "left.png", "right": "right.png", "gt_left": "gt.npy"}

# ------------------------------------------------------------------ meta.json

json_leaf = st.one_of(
    st.none(), st.booleans(), st.integers(min_value=-(10**30), max_value=10**30),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=12),
    st.sampled_from(["left.png", "gt.npy", "", "/", "..", "auto", "\u00e9", "nan"]),
)
json_value = st.recursive(
    json_leaf, lambda inner: st.one_of(st.lists(inner, max_size=3),
                                       st.dictionaries(st.text(max_size=6), inner, max_size=3)),
    max_leaves=8)
files_value = st.one_of(
    json_value,
    st.fixed_dictionaries({}, optional={role: st.one_of(json_value, st.just(name))
                                        for role, name in FILES.items()}),
)
meta_value = st.one_of(
    json_value,
    st.fixed_dictionaries({}, optional={"files": files_value, "gt_scale": json_value,
                                        "invalid_value": json_value, "search": json_value}),
    st.fixed_dictionaries({"files": st.just(FILES)},
                          optional={"gt_scale": json_leaf, "invalid_value": json_leaf,
                                    "search": json_leaf}),
)


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fuzz") / "scene"
    folder.mkdir()
    scene = synthetic.textured_plane()
    cv2.imwrite(str(folder / "left.png"), np.clip(scene.left, 0, 255).astype(np.uint8))
    cv2.imwrite(str(folder / "right.png"), np.clip(scene.right, 0, 255).astype(np.uint8))
    np.save(folder / "gt.npy", np.asarray(scene.gt, dtype=np.float32))
    return folder


def _one_line(exc: Exception, *names: str) -> None:
    text = str(exc)
    assert text and "\n" not in text and "Traceback" not in text, text
    assert any(n in text for n in names), text


@settings(max_examples=160, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(meta=meta_value)
def test_fuzzed_meta_json_is_read_or_refused_in_one_line(scene_dir, meta):
    (scene_dir / "meta.json").write_text(json.dumps(meta, allow_nan=True))
    try:
        scene = load_scene(scene_dir)
    except StereoInputError as exc:
        _one_line(exc, "meta.json", str(scene_dir))
        return
    assert scene.left.shape == scene.gt.shape
    assert 1 <= scene.search < scene.left.shape[1]
    known = np.isfinite(scene.gt)
    assert known.any() and float(scene.gt[known].min()) >= 0


# ---------------------------------------------------------------- options

NUMBERS = st.one_of(
    st.integers(min_value=-(10**25), max_value=10**25).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["nan", "inf", "-inf", "1e400", "-0", "0", "1e-400", "3.5", "-1",
                     "10000000000", "5parsecs", "", " ", "0x10", "1_000"]),
)
OPTIONS = ["--budget", "--seed", "--deadline", "--radius", "--delta", "--gamma", "--stages",
           "--width", "--workers", "--test-timeout", "--from", "--tiles", "--tile-size",
           "--t0", "--q", "--emax", "--probes"]


def _check(argv: list[str]) -> TeacherError | SystemExit | None:
    """Parse and validate `teacher tune` as the command line does; the refusal, if any."""
    try:
        args = build_parser().parse_args(["tune", *argv])
    except SystemExit as exc:
        return exc
    try:
        config = config_from_args(args)
        objective = objective_from_args(args)
    except TeacherError as exc:
        return exc
    # Accepted: every value is in its domain.
    assert config.budget is None or 1 <= config.budget <= 10**8
    assert config.deadline_seconds is None or 0 < config.deadline_seconds < math.inf
    assert 0 <= config.seed < 2**63
    assert 0 < config.gamma < 1 and 0 < config.delta < math.inf and 0 < config.radius < math.inf
    assert 1 <= config.stages <= 100 and (config.width is None or 1 <= config.width)
    assert 0 < objective.q < math.inf and 0 < objective.e_max < math.inf
    assert 0 <= objective.t0 < math.inf and objective.probes >= 0
    assert 16 <= args.tile_size <= 4096 and (args.tiles is None or args.tiles >= 1)
    return None


@settings(max_examples=160, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(choice=st.lists(st.tuples(st.sampled_from(OPTIONS), NUMBERS), min_size=1, max_size=3,
                       unique_by=lambda t: t[0]))
def test_fuzzed_option_values_are_accepted_in_domain_or_refused(capsys, choice):
    argv = [f"{opt}={value}" for opt, value in choice]
    if any(opt == "--budget" for opt, _ in choice) and any(
            opt == "--deadline" for opt, _ in choice):
        argv = [a for a in argv if not a.startswith("--deadline")]
    refusal = _check(argv)
    err = capsys.readouterr().err
    if isinstance(refusal, SystemExit):
        assert refusal.code == 2
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("teacher: "), err
    elif refusal is not None:
        assert refusal.exit_status in (1, 2)
        _one_line(refusal, *(opt for opt, _ in choice), "time", "q ", "e_max", "t0", "probes")


# A few of the same kind through the real command line: exit status, one line, store kept.
THROUGH_CLI = [["--seed=-1"], ["--radius=nan"], ["--delta=inf"], ["--seed=99999999999999999999"],
               ["--stages=1000000000"], ["--budget=99999999999999999999"], ["--tile-size=1"],
               ["--from=-1"]]


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    path = tmp_path_factory.mktemp("fuzzstore") / "kept.db"
    subprocess.run([sys.executable, "-m", "engine.cli", "tune", "--budget", "60", "--tiles",
                    "2", "--time", "work", "--workers", "0", "--quiet", "--store", str(path)],
                   cwd=REPO, check=True, capture_output=True)
    return path


def _dump(path: Path) -> list[str]:
    conn = sqlite3.connect(path)
    try:
        return list(conn.iterdump())
    finally:
        conn.close()


@pytest.mark.parametrize("argv", THROUGH_CLI, ids=[a[0] for a in THROUGH_CLI])
def test_out_of_domain_options_through_the_command_line(store, argv):
    before = _dump(store)
    res = subprocess.run([sys.executable, "-m", "engine.cli", "tune", "--time", "work", *argv,
                          "--store", str(store)], cwd=REPO, capture_output=True, text=True,
                         timeout=300, env={**os.environ, "PYTHONWARNINGS": "ignore"})
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.returncode == 2, res.stderr
    assert len(lines) == 1 and "Traceback" not in res.stderr
    assert argv[0].split("=")[0] in lines[0], lines[0]
    assert _dump(store) == before
