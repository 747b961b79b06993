"""`teacher evaluate`, `compare` and `picture` test a stored run's candidates as the run did.

One small run of each kind that does not tune the plain stereo space --
``--algorithm sgbm``, ``--tune-matcher`` and a user's ``--evaluator`` -- then
its candidates by ``C<id> --store``: evaluate must measure, on every tile the
run tested, the quality the run recorded (the clock is the deterministic work
count), compare must pair them, picture must draw them (or say in one line why
a user's algorithm has no pictures).
"""

from __future__ import annotations

import json
import textwrap

import pytest

from engine.cli import main as teacher
from knowledge_base.store import Store

USER_ALGORITHM = '''
name = "toy"
parameters = [
    {"name": "x", "low": 0, "high": 10, "default": 5},
    {"name": "y", "low": 0, "high": 20, "integer": True, "default": 10},
]
images = ["a", "b", "c"]


def evaluate(params, image):
    shift = {"a": 0.0, "b": 0.5, "c": 1.0}[image]
    return 1.0 / (1.0 + (params["x"] - 3 - shift) ** 2 + (params["y"] - 7) ** 2 / 10)
'''

KINDS = {
    "sgbm": ["--algorithm", "sgbm", "--tiles", "2"],
    "matcher": ["--tune-matcher", "--tiles", "2"],
    "user": None,  # --evaluator FILE: (written per test)
}


@pytest.fixture(scope="module", params=sorted(KINDS))
def stored(request, tmp_path_factory):
    """(kind, store path, {cid: text}, {(cid, image): quality}) of one small finished run."""
    kind = request.param
    d = tmp_path_factory.mktemp(f"stored-{kind}")
    extra = KINDS[kind]
    if extra is None:
        path = d / "toy.py"
        path.write_text(textwrap.dedent(USER_ALGORITHM))
        extra = ["--evaluator", f"{path}:"]
    store = str(d / "run.db")
    assert teacher(["tune", "--budget", "60", "--time", "work", "--workers", "0", "--seed", "1",
                    "--store", store, "--quiet", *extra]) == 0
    s = Store.open(store, create=False)
    run = s.latest_run().run
    texts = {c.cid: c.text for c in s.candidates(run)}
    measured = {(r.cid, r.image): r.quality for r in s.results(run) if not r.failure}
    s.close()
    return kind, store, texts, measured


def _json(capsys, argv) -> dict:
    capsys.readouterr()
    assert teacher(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_evaluate_measures_what_the_run_recorded(stored, capsys):
    kind, store, texts, measured = stored
    cid = max({c for c, _ in measured}, key=lambda c: sum(1 for k in measured if k[0] == c))
    out = _json(capsys, ["evaluate", f"C{cid}", "--store", store, "--json"])
    assert out["candidate"] == texts[cid]
    per_tile = {t["tile"]: t["q"] for t in out["tiles"]}
    recorded = {img: q for (c, img), q in measured.items() if c == cid}
    assert recorded and set(recorded) <= set(per_tile)
    for image, q in recorded.items():
        assert per_tile[image] == pytest.approx(q, rel=1e-6, abs=1e-9), (kind, image)


def test_compare_pairs_two_stored_candidates(stored, capsys):
    kind, store, texts, _ = stored
    a, b = sorted(texts)[:2]
    out = _json(capsys, ["compare", f"C{a}", f"C{b}", "--store", store, "--json"])
    assert out["a"] == f"C{a} {texts[a]}" and out["b"] == f"C{b} {texts[b]}"
    assert out["pairs"] == len(out["per_tile"]) > 0


def test_picture_draws_a_stored_candidate(stored, capsys, tmp_path):
    kind, store, texts, _ = stored
    cid = sorted(texts)[-1]
    capsys.readouterr()
    status = teacher(["picture", f"C{cid}", "--store", store, "--out", str(tmp_path)])
    out, err = capsys.readouterr()
    if kind == "user":
        assert status == 2 and "has no" in err and "\n" not in err.strip()
        return
    assert status == 0, err
    written = out.split()
    assert written and all(p.endswith(".png") for p in written)
    assert all((tmp_path / p.rsplit("/", 1)[-1]).stat().st_size > 1000 for p in written)
