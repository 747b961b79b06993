"""A catalogue of user mistakes, each through the real command line.

Every case must end with exit status 2 (usage) or 1 (runtime), a one-line
message on standard error that names the offending thing, no traceback, and
the store left exactly as it was.
"""

from __future__ import annotations

import json
import os
import sqlite3
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from stereo import synthetic

REPO = Path(__file__).resolve().parents[2]


def _write_scene(folder: Path, *, gt=None, right=None, meta=None, skip_gt=False) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    scene = synthetic.textured_plane()
    left = np.clip(scene.left, 0, 255).astype(np.uint8)
    r = np.clip(scene.right, 0, 255).astype(np.uint8) if right is None else right
    cv2.imwrite(str(folder / "left.png"), left)
    cv2.imwrite(str(folder / "right.png"), r)
    files = {"left": "left.png", "right": "right.png"}
    if not skip_gt:
        g = scene.gt if gt is None else gt
        np.save(folder / "gt.npy", np.asarray(g, dtype=np.float32))
        files["gt_left"] = "gt.npy"
    (folder / "meta.json").write_text(json.dumps(meta or {"files": files}))
    return folder


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    root = tmp_path_factory.mktemp("bad")
    w = {"root": root}
    good = _write_scene(root / "good")
    w["good"] = good
    w["missing"] = root / "no_such_folder"
    notimg = _write_scene(root / "notimage")
    (notimg / "left.png").write_text("this is not an image")
    w["notimage"] = notimg
    empty = _write_scene(root / "zerobyte")
    (empty / "left.png").write_bytes(b"")
    w["zerobyte"] = empty
    w["sizes"] = _write_scene(root / "sizes", right=np.zeros((100, 100), np.uint8))
    w["gtsize"] = _write_scene(root / "gtsize", gt=np.full((50, 60), 5.0))
    w["gtinvalid"] = _write_scene(root / "gtinvalid", gt=np.full((128, 224), np.nan))
    w["gtnegative"] = _write_scene(root / "gtnegative", gt=np.full((128, 224), -4.0))
    scale = _write_scene(root / "gtscale")
    (scale / "meta.json").write_text(json.dumps({
        "files": {"left": "left.png", "right": "right.png", "gt_left": "gt.npy"},
        "gt_scale": 0.01}))
    w["gtscale"] = scale
    w["nogt"] = _write_scene(root / "nogt", skip_gt=True)
    huge = _write_scene(root / "huge")
    data = bytearray((huge / "left.png").read_bytes())
    data[16:20] = (200_000).to_bytes(4, "big")
    data[20:24] = (200_000).to_bytes(4, "big")
    (huge / "left.png").write_bytes(bytes(data))
    w["huge"] = huge
    rules = root / "rules"
    (rules / "syntax").mkdir(parents=True)
    (rules / "syntax" / "broken.py").write_text("def oops(:\n    pass\n")
    (rules / "field").mkdir()
    (rules / "field" / "unknown_field.py").write_text(
        "from knowledge_base.expert import Rule\n"
        "from knowledge_base.facts import Candidate\n\n"
        "class Mine:\n"
        "    @Rule(Candidate(colour='red'), salience=75)\n"
        "    def red(self):\n"
        "        '''never'''\n"
    )
    (rules / "dup").mkdir()
    (rules / "dup" / "dup.py").write_text(
        "from knowledge_base.expert import Rule\n"
        "from knowledge_base.facts import Candidate\n\n"
        "class Mine:\n"
        "    @Rule(Candidate(), salience=5)\n"
        "    def fold_result(self):\n"
        "        '''shadows a built-in rule'''\n"
    )
    (rules / "rank").mkdir()
    (rules / "rank" / "rank.py").write_text(
        "from knowledge_base.expert import Rule\n"
        "from knowledge_base.facts import Candidate\n\n"
        "class Mine:\n"
        "    @Rule(Candidate(), salience=100)\n"
        "    def my_rule(self):\n"
        "        '''same rank as fold_result'''\n"
    )
    (rules / "exits").mkdir()
    (rules / "exits" / "bye.py").write_text("import sys\nsys.exit(3)\n")
    (rules / "osexit").mkdir()
    (rules / "osexit" / "gone.py").write_text("import os\nos._exit(0)\n")
    (rules / "spins").mkdir()
    (rules / "spins" / "spin.py").write_text("while True:\n    pass\n")
    w["rules"] = rules
    # meta.json of the wrong types, shapes and nesting, and numbers out of their domain
    files = {"left": "left.png", "right": "right.png", "gt_left": "gt.npy"}
    for name, text in META_CASES.items():
        folder = _write_scene(root / name)
        (folder / "meta.json").write_text(text.replace("FILES", json.dumps(files)))
        w[name] = folder
    # images the decoder reads half of, printing its own lines
    half = _write_scene(root / "png_half")
    data = (half / "left.png").read_bytes()
    (half / "left.png").write_bytes(data[: len(data) // 2])
    w["png_half"] = half
    jpg = _write_scene(root / "jpg_half")
    ok, enc = cv2.imencode(".jpg", cv2.imread(str(jpg / "left.png"), cv2.IMREAD_GRAYSCALE))
    (jpg / "left.jpg").write_bytes(enc.tobytes()[: len(enc) // 2])
    (jpg / "meta.json").write_text(json.dumps({"files": {**files, "left": "left.jpg"}}))
    w["jpg_half"] = jpg
    crc = _write_scene(root / "png_crc")
    data = bytearray((crc / "left.png").read_bytes())
    data[40] ^= 0xFF
    (crc / "left.png").write_bytes(bytes(data))
    w["png_crc"] = crc
    # user evaluators that exit, print, return extremes or fail on every test
    ev = root / "ev"
    ev.mkdir()
    head = ('name = "toy"\nparameters = [{"name": "x", "low": 0, "high": 10, "default": 5}]\n'
            'images = ["a", "b", "c"]\n')
    for name, body in EVALUATORS.items():
        (ev / f"{name}.py").write_text(head + body)
    w["ev"] = ev
    store = root / "store.db"
    subprocess.run([sys.executable, "-m", "engine.cli", "tune", "--budget", "60", "--db",
                    str(good), "--time", "work", "--quiet", "--store", str(store)],
                   check=True, cwd=REPO, capture_output=True)
    w["store"] = store
    notstore = root / "notstore.db"
    notstore.write_text("plain text, not a database\n" * 10)
    w["notstore"] = notstore
    readonly = root / "ro"
    readonly.mkdir()
    w["readonly"] = readonly
    return w


def _dump(path: Path) -> list[str]:
    if not path.exists():
        return []
    conn = sqlite3.connect(path)
    try:
        return list(conn.iterdump())
    finally:
        conn.close()


T = "tune --budget 60 --time work"
# A user's evaluator, on a store of its own: {ev}/NAME.py, {root}/NAME-W.db
U = "tune --budget 60 --quiet --evaluator {ev}/%s.py --workers %d --store {root}/%s-%d.db"

META_CASES = {
    "meta_list": "[1, 2]",
    "meta_null": "null",
    "meta_deep": "[" * 100000 + "]" * 100000,
    "meta_deep_files": '{"files": ' + '{"a":' * 50000 + "1" + "}" * 50000 + "}",
    "meta_huge_file": '{"files": FILES, "pad": "' + "x" * (2 << 20) + '"}',
    "files_list": '{"files": ["left.png"]}',
    "files_left_number": '{"files": {"left": 5}}',
    "files_left_empty": '{"files": {"left": ""}}',
    "scale_text": '{"files": FILES, "gt_scale": "eight"}',
    "scale_bool": '{"files": FILES, "gt_scale": true}',
    "scale_nan": '{"files": FILES, "gt_scale": NaN}',
    "scale_inf": '{"files": FILES, "gt_scale": Infinity}',
    "scale_huge": '{"files": FILES, "gt_scale": 1e300}',
    "invalid_list": '{"files": FILES, "invalid_value": [0]}',
    "invalid_nan": '{"files": FILES, "invalid_value": NaN}',
    "search_negative": '{"files": FILES, "search": -5}',
    "search_zero": '{"files": FILES, "search": 0}',
    "search_huge": '{"files": FILES, "search": 1000000000000}',
    "search_fraction": '{"files": FILES, "search": 3.7}',
    "search_text": '{"files": FILES, "search": "32"}',
    "search_inf": '{"files": FILES, "search": Infinity}',
}
EVALUATORS = {
    "exits": "import sys\ndef evaluate(params, image):\n    sys.exit(4)\n",
    "fails": "def evaluate(params, image):\n    raise RuntimeError('broken')\n",
    "infinite": "def evaluate(params, image):\n    return float('inf')\n",
    "negative": "def evaluate(params, image):\n    return -1e308\n",
    "dies": "import os\ndef evaluate(params, image):\n    os._exit(5)\n",
}

CASES = [
    # (id, command with {placeholders}, exit status, words the message must contain)
    ("db-missing", "evaluate seed5 --db {missing}", 2, ["no_such_folder"]),
    ("image-unreadable", "evaluate seed5 --db {notimage}", 2, ["left.png"]),
    ("image-zero-byte", "evaluate seed5 --db {zerobyte}", 2, ["left.png", "empty"]),
    ("views-differ", "evaluate seed5 --db {sizes}", 2, ["right"]),
    ("gt-wrong-size", "evaluate seed5 --db {gtsize}", 2, ["ground truth"]),
    ("gt-all-invalid", "evaluate seed5 --db {gtinvalid}", 2, ["ground-truth"]),
    ("gt-negative", "evaluate seed5 --db {gtnegative}", 2, ["gt_scale"]),
    ("gt-scale-absurd", "evaluate seed5 --db {gtscale}", 2, ["gt_scale"]),
    ("scene-without-gt", "evaluate seed5 --db {nogt}", 2, ["gt"]),
    ("image-absurd-size", "evaluate seed5 --db {huge}", 2, ["pixels", "limit"]),
    ("candidate-short", "evaluate 2.4-2.0", 2, ["2.4-2.0", "sigma-low-high"]),
    ("candidate-letters", "evaluate a-b-c", 2, ["a-b-c", "non-number"]),
    ("candidate-slash", "evaluate /", 2, ["channel"]),
    ("candidate-sigma-range", "evaluate 9.0-2.0-5.0", 2, ["sigma", "0.1..5"]),
    ("candidate-low-above-high", "evaluate 1.0-6.0-5.0", 2, ["low", "high"]),
    ("candidate-50-channels", "evaluate " + "/".join(["1.0-2.0-5.0"] * 50), 2,
     ["50 channels"]),
    ("emax-zero", "evaluate seed5 --emax 0", 2, ["emax"]),
    ("t0-negative", "evaluate seed5 --t0=-3ms", 2, ["t0"]),
    ("q-zero", "evaluate seed5 --q 0", 2, ["q"]),
    ("budget-zero", "tune --budget 0 --store {store}", 2, ["budget"]),
    ("budget-below-presample", "tune --budget 20 --store {store}", 2, ["presample"]),
    ("deadline-unknown-unit", "tune --deadline 5parsecs --store {store}", 2, ["5parsecs"]),
    ("rules-syntax-error", T + " --store {store} --rules {rules}/syntax", 2,
     ["broken.py", "line 1"]),
    ("rules-unknown-field", T + " --store {store} --rules {rules}/field", 2,
     ["unknown_field.py", "colour"]),
    ("rules-duplicate-name", T + " --store {store} --rules {rules}/dup", 2,
     ["fold_result", "rename"]),
    ("rules-duplicate-rank", T + " --store {store} --rules {rules}/rank", 2,
     ["my_rule", "rank 100"]),
    ("rules-folder-missing", T + " --store {store} --rules {missing}", 2, ["--rules"]),
    ("store-dir-missing", T + " --store {missing}/x.db", 2, ["does not exist"]),
    ("store-dir-readonly", T + " --store /proc/teacher.db", 2, ["/proc"]),
    ("store-not-teacher", "runs --store {notstore}", 1, ["not a TEACHER store"]),
    ("store-absent-for-why", "why C1 --store {missing}.db", 2, ["does not exist"]),
    ("why-unknown-candidate", "why C999 --store {store}", 2, ["C999"]),
    ("show-unknown-run", "show 99 --store {store}", 2, ["run 99"]),
    ("seed-unknown-name", T + " --seeds seed9 --store {store}", 2, ["seed9"]),
    ("strategy-unknown", T + " --strategy bogus --store {store}", 2, ["bogus"]),
    ("gamma-out-of-range", T + " --gamma 1.5 --store {store}", 2, ["gamma"]),
    ("candidate-id-malformed", "why banana --store {store}", 2, ["banana"]),
    ("width-zero", T + " --width 0 --store {store}", 2, ["--width 0"]),
    ("resume-unknown-run", "tune --resume 99 --store {store}", 2, ["run 99"]),
    ("resume-finished-run", "tune --resume 1 --store {store}", 2, ["finished"]),
    ("resume-without-store", "tune --resume --store {missing}.db", 2, ["does not exist"]),
    # issue 18: meta.json of the wrong shape, type or nesting
    *[(f"meta-{name}", f"evaluate seed5 --db {{{name}}}", 2, ["meta.json"])
      for name in META_CASES],
    # issue 18: images the decoder half reads, printing its own lines
    ("image-png-half", "evaluate seed5 --db {png_half}", 2, ["left.png", "damaged"]),
    ("image-jpg-half", "evaluate seed5 --db {jpg_half}", 2, ["left.jpg", "damaged"]),
    ("image-png-bad-crc", "evaluate seed5 --db {png_crc}", 2, ["left.png"]),
    # issue 18: rule files that exit or never return at import
    ("rules-exit-at-import", T + " --store {store} --rules {rules}/exits", 2,
     ["bye.py", "exit"]),
    ("rules-os-exit-at-import", T + " --store {store} --rules {rules}/osexit", 2,
     ["gone.py", "ends the process"]),
    ("rules-loop-at-import", T + " --store {store} --rules {rules}/spins", 2,
     ["spin.py", "importing within"]),
    # issue 18: numeric options outside their domain
    ("seed-negative", T + " --seed=-1 --store {store}", 2, ["--seed -1"]),
    ("seed-huge", T + " --seed 99999999999999999999 --store {store}", 2, ["--seed"]),
    ("radius-nan", T + " --radius nan --store {store}", 2, ["--radius nan"]),
    ("radius-huge", T + " --radius 1e308 --store {store}", 2, ["--radius"]),
    ("delta-infinite", T + " --delta inf --store {store}", 2, ["--delta inf"]),
    ("deadline-infinite", "tune --deadline 1e400s --store {store}", 2, ["1e400s"]),
    ("budget-huge", "tune --budget 99999999999999999999 --store {store}", 2, ["--budget"]),
    ("stages-huge", T + " --stages 1000000000 --store {store}", 2, ["--stages"]),
    ("width-huge", T + " --width 1000000000 --store {store}", 2, ["--width"]),
    ("from-negative", T + " --from=-1 --store {store}", 2, ["--from -1"]),
    ("tile-size-one", T + " --tile-size 1 --store {store}", 2, ["--tile-size"]),
    ("test-timeout-zero", T + " --test-timeout 0 --store {store}", 2, ["--test-timeout"]),
    ("candidate-id-negative", "why C-1 --store {store}", 2, ["C-1"]),
    ("candidate-id-huge", "why C99999999999999999999 --store {store}", 2, ["C99999"]),
    ("show-run-huge", "show 99999999999999999999 --store {store}", 2, ["99999999999999999999"]),
    ("resume-run-negative", "tune --resume=-5 --store {store}", 2, ["-5"]),
    # issue 18: user evaluators that exit, return extremes or fail on every test
    *[(f"evaluator-{name}-width-{w}", U % (name, w, name, w), 1, ["all", "tests failed"])
      for name in ("exits", "fails", "infinite", "negative") for w in (0, 2)],
    ("evaluator-dies-width-2", U % ("dies", 2, "dies", 2), 1, ["tests failed", "died"]),
    # a deadline that passes before any test is back (here a first test takes 3 s)
    ("deadline-before-any-result", "tune --algorithm sleep:3s --deadline 1s --time wall "
     "--workers 1 --quiet --store {root}/deadline.db", 1, ["--deadline 1s", "no test finished"]),
]


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_clear_line(world, case):
    _, command, status, words = case
    args = command.format(**{k: str(v) for k, v in world.items()}).split()
    before = _dump(world["store"])
    res = subprocess.run([sys.executable, "-m", "engine.cli", *args], capture_output=True,
                         text=True, cwd=world["root"], timeout=600,
                         env={**os.environ, "PYTHONWARNINGS": "ignore",
                              "PYTHONPATH": str(REPO),
                              # a short limit only where it must be reached: a normal
                              # rule file's probe can take over 5 s on a loaded machine
                              "TEACHER_IMPORT_TIMEOUT": "5" if case[0] == "rules-loop-at-import"
                              else "60"})
    err = res.stderr.strip()
    assert res.returncode == status, (res.returncode, err, res.stdout[-500:])
    assert "Traceback" not in err and "Traceback" not in res.stdout
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert _dump(world["store"]) == before


def test_an_evaluator_printing_to_stdout_leaves_json_intact(world):
    """What a user's evaluator prints (here or in a worker) goes to stderr, never into
    the one JSON object on stdout."""
    (world["ev"] / "chatty.py").write_text(
        'name = "toy"\nparameters = [{"name": "x", "low": 0, "high": 10}]\n'
        'images = ["a", "b", "c"]\n'
        "def evaluate(params, image):\n    print('noise on stdout')\n"
        "    return params['x'] / 10\n")
    for workers in ("0", "2"):
        res = subprocess.run([sys.executable, "-m", "engine.cli", "tune", "--budget", "60",
                              "--evaluator", f"{world['ev']}/chatty.py", "--workers", workers,
                              "--json", "--store", str(world["root"] / f"chatty{workers}.db")],
                             capture_output=True, text=True, cwd=world["root"], timeout=600,
                             env={**os.environ, "PYTHONPATH": str(REPO)})
        assert res.returncode == 0, res.stderr[-500:]
        assert json.loads(res.stdout)["selected"]
        assert "noise on stdout" in res.stderr and "noise on stdout" not in res.stdout
