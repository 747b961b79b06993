"""Built-in and user algorithms: one evaluator conformance test, the loader, the spaces."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from engine.algorithms.analytic import AnalyticEvaluator
from engine.algorithms.registry import MATCHER_PARAMETERS, load_evaluator, stereo_space, user_space
from engine.algorithms.sgbm import SgbmEvaluator
from engine.algorithms.stereo import StereoEvaluator
from engine.algorithms.stereo_matcher import MatcherStereoEvaluator
from knowledge_base.errors import UsageError
from knowledge_base.space import Params
from stereo import Database, Objective
from stereo.synthetic import layered, textured_plane
from tests.conformance import EvaluatorConformance

REPO = Path(__file__).resolve().parents[3]

USER_ALGORITHM = '''
"""A toy algorithm: quality peaks at x = 3, y = 7; image 'bad' always fails."""

name = "toy"
parameters = [
    {"name": "x", "low": 0, "high": 10, "unit": "px", "default": 5},
    {"name": "y", "low": 0, "high": 20, "integer": True, "default": 10},
]
images = ["a", "b", "c", "d"]


def evaluate(params, image):
    if image == "bad" or params["x"] > 9.5:
        raise ValueError("x too large")
    assert isinstance(params["y"], int)
    q = math.exp(-((params["x"] - 3) ** 2 + (params["y"] - 7) ** 2 / 4) / 8)
    return q, {"offset": abs(params["x"] - 3)}


import math  # noqa: E402
'''


@pytest.fixture(scope="module")
def database():
    return Database((textured_plane(size=(140, 300)), layered(size=(140, 300))))


@pytest.fixture
def user_file(tmp_path):
    path = tmp_path / "toy_algorithm.py"
    path.write_text(textwrap.dedent(USER_ALGORITHM))
    return path


class TestSgbm(EvaluatorConformance):
    @pytest.fixture
    def evaluator(self, database):
        return SgbmEvaluator(database, Objective(time="work"))

    @pytest.fixture
    def bad(self):
        return Params(())


class TestUserCallable(EvaluatorConformance):
    @pytest.fixture
    def evaluator(self, user_file):
        return load_evaluator(f"{user_file}:")

    @pytest.fixture
    def bad(self):
        return Params(((9.8, 3.0),))

    def test_its_space_reads_the_user_parameters(self, evaluator):
        space = evaluator.space
        assert space.channel[1].integer and space.format(space.parse("default")) == "5.00-10"


class TestMatcherStereo(EvaluatorConformance):
    @pytest.fixture
    def evaluator(self, database):
        return MatcherStereoEvaluator(database, Objective(time="work"), tune_matcher=True)

    @pytest.fixture
    def bad(self):
        # low above high: the matcher refuses it, the evaluator reports a failed test.
        return Params(((2.0, 9.0, 5.0),), tuple(p.default for p in MATCHER_PARAMETERS))


class TestStereo(EvaluatorConformance):
    @pytest.fixture
    def evaluator(self, database):
        return StereoEvaluator(database, Objective(time="work"))

    @pytest.fixture
    def bad(self):
        return Params(((2.0, 9.0, 5.0),))


class TestAnalytic(EvaluatorConformance):
    @pytest.fixture
    def evaluator(self):
        return AnalyticEvaluator(stereo_space(), n_images=4)

    @pytest.fixture
    def bad(self):
        return None


def test_user_results_become_measurements(user_file):
    ev = load_evaluator(str(user_file))
    m = ev.evaluate(ev.space.parse("3-7"), "a")
    assert m.quality == pytest.approx(1.0) and m.components == {"offset": 0.0}
    assert ev.name == "toy"


def test_a_user_evaluator_that_raises_is_a_failed_test(user_file):
    ev = load_evaluator(str(user_file))
    m = ev.evaluate(ev.space.parse("9.8-7"), "a")
    assert m.failure == "a: ValueError: x too large"


@pytest.mark.parametrize("spec, says", [
    ("no_such_module_xyz:thing", "cannot import no_such_module_xyz"),
    ("json:nothing", "json has no attribute 'nothing'"),
    ("json", "has no attribute 'parameters'"),
    ("/no/such/file.py:x", "no file"),
])
def test_loader_errors_are_one_line(spec, says):
    with pytest.raises(UsageError) as err:
        load_evaluator(spec)
    assert says in str(err.value) and "\n" not in str(err.value)


def test_user_space_takes_negative_ranges():
    space = user_space([{"name": "gain", "low": -1, "high": 1},
                        {"name": "bias", "low": -9, "high": -3, "integer": True}])
    p = space.parse(space.named["default"])
    assert space.by_name(p) == {"gain": 0.0, "bias": -6}
    assert space.parse(space.format(p)) == p


def test_old_candidate_strings_parse_in_the_matcher_space():
    space = stereo_space(tune_matcher=True)
    old = "2.4-2.0-5.0/1.7-2.0-5.0/1.0-2.0-5.0"
    p = space.parse(old)
    assert p.shared == tuple(x.default for x in space.shared)
    assert space.format(p) == old and p.channels == stereo_space().parse(old).channels
    q = space.parse(old + ":gradient=10,orientation=30")
    assert dict(zip((x.name for x in space.shared), q.shared))["orientation"] == 30.0
    assert space.parse(space.format(q)) == q


def test_the_default_space_is_table_5_1():
    assert stereo_space().shared == ()
    with pytest.raises(UsageError):
        stereo_space().parse("1.3-2.0-5.0:gradient=10")


def test_candidate_matcher_options_reach_the_matcher(database):
    ev = MatcherStereoEvaluator(database, Objective(time="work"), tune_matcher=True)
    image = ev.images()[0]
    opts = ev.options(ev.space.parse("1.3-2.0-5.0:gradient=20,window=0.5,vertical=2"), image)
    assert opts["gradient"] == 20 and opts["vertical"] == 2
    assert opts["search"] == pytest.approx(0.5 * database.views(image).search)
    d = ev.evaluate(ev.space.parse("seed1"), image).diagnostics
    assert d["pixels"] > 0 and d["t0"] == ev.objective.t0 and d["time"] > 0


def test_tune_a_user_algorithm_from_the_command_line(user_file, tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "engine.cli", "tune", "--evaluator", f"{user_file}:",
         "--budget", "80", "--store", str(tmp_path / "t.db"), "--quiet"],
        capture_output=True, text=True, check=False, cwd=REPO, timeout=600)
    assert out.returncode == 0, out.stderr
    _, estimate = out.stdout.strip().splitlines()[-1].split("\t")
    assert float(estimate) > 0


def test_tune_sgbm_from_the_command_line(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "engine.cli", "tune", "--algorithm", "sgbm", "--budget", "80",
         "--tiles", "2", "--time", "work", "--store", str(tmp_path / "t.db"), "--quiet"],
        capture_output=True, text=True, check=False, cwd=REPO, timeout=600)
    assert out.returncode == 0, out.stderr
    text, estimate = out.stdout.strip().splitlines()[-1].split("\t")
    assert len(text.split("-")) == 8 and float(estimate) > 0


def test_a_module_evaluator_imports_from_the_working_directory(user_file, tmp_path):
    # `--evaluator mymod:obj` from the folder that holds mymod.py, no PYTHONPATH.
    (tmp_path / "mymod.py").write_text(Path(user_file).read_text())
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(REPO)  # where the package lives, never the user's folder
    out = subprocess.run(
        # The console script, as a user runs it: unlike `python -m`, it does not put
        # the working directory on sys.path by itself.
        [str(Path(sys.executable).parent / "teacher"), "tune", "--evaluator", "mymod:", "--budget", "80",
         "--workers", "2", "--store", str(tmp_path / "t.db"), "--quiet"],
        capture_output=True, text=True, check=False, cwd=tmp_path, env=env, timeout=600)
    assert out.returncode == 0, out.stderr
    _, estimate = out.stdout.strip().splitlines()[-1].split("\t")
    assert float(estimate) > 0
