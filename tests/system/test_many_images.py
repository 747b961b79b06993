"""A database big enough for the statistics: every scene below a folder, small tiles,
and a fixed random subset of K tiles (issue 13)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from engine.algorithms.stereo import DatabaseSpec
from engine.cli import main
from stereo import Database, StereoInputError, load_scenes
from tests.stereo.test_database import write_scene

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def nested(tmp_path_factory):
    """root/set_a/{a1,a2} and root/deeper/set_b/b1: scenes two and three levels down."""
    root = tmp_path_factory.mktemp("nested")
    write_scene(root / "set_a" / "a2")
    write_scene(root / "set_a" / "a1", gt_format="npz")
    write_scene(root / "deeper" / "set_b" / "b1")
    (root / "deeper" / "notes").mkdir()
    return root


def test_every_scene_below_a_folder_is_found_in_name_order(nested):
    assert [s.name for s in load_scenes(nested)] == ["a1", "a2", "b1"]
    db = Database.open(nested, tile_size=64)
    assert {t.scene for t in db.tiles} == {"a1", "a2", "b1"}


def test_64_px_tiles_are_four_times_as_many(nested):
    big, small = Database.open(nested), Database.open(nested, tile_size=64)
    assert len(small.tiles) >= 3 * len(big.tiles)
    assert all(t.size == 64 and t.roi[2] - t.roi[0] == 64 for t in small.tiles)
    v = small.views(small.ids()[0])
    assert v.gt_tile.shape == (64, 64)


def test_a_random_subset_is_fixed_by_its_seed_and_kept_in_database_order(nested):
    full = Database.open(nested, tile_size=32).ids()
    a = Database.open(nested, tile_size=32, limit=7, sample_seed=3).ids()
    b = Database.open(nested, tile_size=32, limit=7, sample_seed=3).ids()
    c = Database.open(nested, tile_size=32, limit=7, sample_seed=4).ids()
    even = Database.open(nested, tile_size=32, limit=7).ids()
    assert a == b and len(a) == 7 and set(a) <= set(full)
    assert a == sorted(a, key=full.index)
    assert a != c and a != even


def test_the_same_seed_gives_the_same_tiles_in_another_process(nested):
    code = ("from stereo import Database; import sys; "
            "print(' '.join(Database.open(sys.argv[1], tile_size=32, limit=5, "
            "sample_seed=11).ids()))")
    env = {"PYTHONHASHSEED": "123", "PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"}
    out = subprocess.run([sys.executable, "-c", code, str(nested)], capture_output=True,
                         text=True, env=env, check=True).stdout.strip()
    assert out.split() == Database.open(nested, tile_size=32, limit=5, sample_seed=11).ids()


def test_more_tiles_than_the_database_has_is_refused(nested):
    n = len(Database.open(nested).tiles)
    with pytest.raises(StereoInputError, match=f"at most {n}"):
        Database.open(nested, limit=n + 1, sample_seed=0)


def test_every_shared_scene_at_64_px():
    data = REPO.parent / "shared" / "data"
    if not (data / "middlebury").is_dir():
        pytest.skip("no shared scenes beside the repository")
    db = DatabaseSpec(str(data), tile_size=64).open()
    assert len(db.scenes) == 14 and len(db.tiles) > 300


def _one_line(capsys, argv) -> str:
    try:
        status = main(argv)
    except SystemExit as exc:  # argparse refuses before a command runs
        status = exc.code
    assert status == 2
    err = capsys.readouterr().err.strip()
    assert err and "\n" not in err and "Traceback" not in err
    return err


@pytest.mark.parametrize("argv, words", [
    (["--tile", "0"], ["'0'", "at least 1"]),
    (["--tile", "x"], ["'x'", "whole number"]),
    (["--tile", "8"], ["'8'", "16"]),
    (["--tile", "4000"], ["no tile", "smaller"]),
    (["--tiles", "0"], ["'0'", "at least 1"]),
    (["--tiles", "999"], ["--tiles 999", "at most"]),
    (["--tiles", "3", "--tile-seed", "-1"], ["'-1'", "0 or more"]),
    (["--tile-seed", "3"], ["--tile-seed 3", "--tiles N"]),
])
def test_bad_tile_options_are_one_line_and_exit_2(nested, capsys, argv, words):
    err = _one_line(capsys, ["evaluate", "seed1", "--db", str(nested), "--time", "work", *argv])
    for w in words:
        assert w in err


def test_evaluate_on_a_random_subset_of_64_px_tiles(nested, capsys):
    argv = ["evaluate", "seed1", "--db", str(nested), "--tile", "64", "--tiles", "4",
            "--tile-seed", "2", "--time", "work", "--json"]
    assert main(argv) == 0
    import json

    out = json.loads(capsys.readouterr().out)
    want = Database.open(nested, tile_size=64, limit=4, sample_seed=2).ids()
    assert [t["tile"] for t in out["tiles"]] == want
    assert "tile seed 2" in out["database"]


def test_a_run_stores_its_tile_subset_and_resume_rebuilds_it(nested, tmp_path, capsys):
    from knowledge_base.store import Store

    store = tmp_path / "t.db"
    assert main(["tune", "--budget", "60", "--db", str(nested), "--tile", "32", "--tiles", "9",
                 "--tile-seed", "5", "--time", "work", "--workers", "0", "--quiet",
                 "--store", str(store)]) == 0
    with Store.open(store, create=False) as s:
        run = s.latest_run()
        ev = run.config["evaluator"]
        images = {r.image for r in s.results(run.run)}
    assert ev["tile_size"] == 32 and ev["tiles"] == 9 and ev["tile_seed"] == 5
    subset = Database.open(nested, tile_size=32, limit=9, sample_seed=5).ids()
    assert images <= set(subset)
    # What `teacher tune --resume` rebuilds from the record: the same nine tiles.
    from engine.algorithms import builder

    assert list(builder.build_evaluator(ev).images()) == subset
