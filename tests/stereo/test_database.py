"""Scene folders, readers, tiles, and the one-line errors for bad input."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from stereo import BUILTIN, Database, StereoInputError, load_scene, load_scenes, read_pfm
from stereo.synthetic import textured_plane


def write_scene(folder: Path, *, gt_format: str = "png", scale: float = 8.0,
                meta: bool = True, shape: tuple[int, int] = (140, 300)) -> Path:
    scene = textured_plane(6.0, size=shape)
    folder.mkdir(parents=True)
    cv2.imwrite(str(folder / "left.png"), scene.left.astype(np.uint8))
    cv2.imwrite(str(folder / "right.png"), scene.right.astype(np.uint8))
    gt = scene.gt.copy()
    gt[:4] = np.nan  # some unknown pixels
    if gt_format == "png":
        raw = np.where(np.isfinite(gt), gt * scale, 0).round().astype(np.uint8)
        cv2.imwrite(str(folder / "disp.png"), raw)
        name = "disp.png"
    elif gt_format == "pfm":
        name = "gt.pfm"
        with open(folder / name, "wb") as fh:
            fh.write(b"Pf\n%d %d\n-1.0\n" % (gt.shape[1], gt.shape[0]))
            np.flipud(np.where(np.isfinite(gt), gt, np.inf)).astype("<f4").tofile(fh)
        scale = 1.0
    else:
        name = "gt.npz"
        np.savez(folder / name, disparity=gt)
        scale = 1.0
    if meta:
        (folder / "meta.json").write_text(json.dumps({
            "files": {"left": "left.png", "right": "right.png", "gt_left": name},
            "gt_scale": scale, "invalid_value": 0 if gt_format == "png" else None,
        }))
    return folder


@pytest.mark.parametrize("fmt", ["png", "pfm", "npz"])
def test_scene_folder_reads_every_ground_truth_format(tmp_path, fmt):
    scene = load_scene(write_scene(tmp_path / "s", gt_format=fmt))
    known = np.isfinite(scene.gt)
    assert not known[:4].any() and known[4:].all()
    np.testing.assert_allclose(scene.gt[known], 6.0, atol=0.07)
    assert scene.search == 16


def test_scene_folder_without_meta_json_uses_the_conventional_names(tmp_path):
    scene = load_scene(write_scene(tmp_path / "s", gt_format="pfm", meta=False))
    assert scene.name == "s" and np.isfinite(scene.gt).mean() > 0.9


def test_pfm_reader_flips_to_top_row_first(tmp_path):
    arr = np.arange(12, dtype=np.float32).reshape(3, 4)
    with open(tmp_path / "a.pfm", "wb") as fh:
        fh.write(b"Pf\n4 3\n-1.0\n")
        np.flipud(arr).astype("<f4").tofile(fh)
    np.testing.assert_array_equal(read_pfm(tmp_path / "a.pfm"), arr)


def test_tiles_have_stable_ids_a_left_margin_and_a_scored_roi(tmp_path):
    db = Database.open(write_scene(tmp_path / "s"), tile_size=128)
    assert db.ids() == ["s@16,0", "s@144,0"]
    v = db.views("s@16,0")
    assert v.tile.box == (0, 0, 144, 134)
    assert v.tile.roi == (16, 0, 144, 128)
    assert v.left.shape == v.right.shape == v.gt.shape == (134, 144)
    assert v.gt_tile.shape == (128, 128)
    # A margin as wide as the search range, where the scene allows it.
    assert db.views("s@144,0").tile.box[0] == 144 - 16


def test_a_folder_of_scenes_follows_symlinks_in_name_order(tmp_path):
    write_scene(tmp_path / "store" / "b")
    root = tmp_path / "db"
    root.mkdir()
    (root / "b").symlink_to(tmp_path / "store" / "b")
    write_scene(root / "a", gt_format="npz")
    (root / "notes").mkdir()  # not a scene: ignored
    assert [s.name for s in load_scenes(root)] == ["a", "b"]
    db = Database.open(root)
    assert db.ids()[0].startswith("a@") and db.ids()[-1].startswith("b@")


def test_limit_spreads_a_subset_over_the_database(tmp_path):
    full = Database.open(None)
    part = Database.open(None, limit=4)
    assert len(part.ids()) == 4
    assert set(part.ids()) <= set(full.ids())
    assert part.ids()[0] == full.ids()[0] and part.ids()[-1] == full.ids()[-1]


def test_builtin_database_is_the_motorcycle_pair():
    db = Database.open(None)
    scene = db.scene(BUILTIN)
    assert scene.shape == (500, 741)
    lo, hi = scene.disparity_range
    assert 7 < lo < 8 and 59 < hi < 60
    assert 0.9 < scene.known_fraction < 0.95  # +inf marks 7% unknown
    assert len(db.ids()) == 15 and db.ids()[0] == "motorcycle@64,0"


def one_line_error(path, *args) -> str:
    with pytest.raises(StereoInputError) as info:
        Database.open(path, *args)
    message = str(info.value)
    assert "\n" not in message
    return message


def test_unreadable_image_is_named(tmp_path):
    folder = write_scene(tmp_path / "s")
    (folder / "right.png").write_bytes(b"not a png")
    assert "right.png" in one_line_error(folder)


def test_left_right_size_mismatch_is_named(tmp_path):
    folder = write_scene(tmp_path / "s")
    img = cv2.imread(str(folder / "right.png"))
    cv2.imwrite(str(folder / "right.png"), img[:, :-3])
    msg = one_line_error(folder)
    assert "right.png" in msg and "rectified pair" in msg


def test_ground_truth_of_the_wrong_size_is_named(tmp_path):
    folder = write_scene(tmp_path / "s")
    cv2.imwrite(str(folder / "disp.png"), np.full((10, 10), 48, np.uint8))
    msg = one_line_error(folder)
    assert "disp.png" in msg and "full size" in msg


def test_absurd_scale_is_named(tmp_path):
    folder = write_scene(tmp_path / "s")
    meta = json.loads((folder / "meta.json").read_text())
    meta["gt_scale"] = 0.25  # disparities of 6 * 8 * 4 = 192 px on a 300-px image
    (folder / "meta.json").write_text(json.dumps(meta))
    assert "gt_scale" in one_line_error(folder)


def test_empty_scene_is_named(tmp_path):
    folder = write_scene(tmp_path / "s")
    cv2.imwrite(str(folder / "disp.png"), np.zeros((140, 300), np.uint8))
    assert "no ground-truth pixel" in one_line_error(folder)


def test_folder_without_scenes_says_what_a_scene_is(tmp_path):
    (tmp_path / "empty").mkdir()
    assert "meta.json" in one_line_error(tmp_path / "empty")
    assert "no such folder" in one_line_error(tmp_path / "missing")


def test_missing_view_is_named(tmp_path):
    folder = write_scene(tmp_path / "s")
    (folder / "left.png").unlink()
    assert "left.png" in one_line_error(folder)
