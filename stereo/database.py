"""The image database: stereo scenes with ground truth, cut into test tiles (thesis 5.4).

A *scene* is a folder holding a rectified pair and the left view's ground-truth
disparity.  Its ``meta.json`` (the format of the shared Middlebury scenes) says
which file is which and how to read the ground truth::

    {
      "files": {"left": "left.png", "right": "right.png", "gt_left": "disp2.pgm"},
      "gt_scale": 8,          # disparity in px = raw value / gt_scale   (default 1)
      "invalid_value": 0,     # raw value meaning "unknown"             (default: 0 for
                              #   8/16-bit PNG/PGM, none for PFM/NPZ/NPY)
      "search": 32            # optional: search range in px (default below)
    }

Other keys are ignored.  Without ``meta.json`` a folder is read by convention:
``left.*`` and ``right.*`` (PNG, PGM/PPM), and ground truth ``gt.*``, ``disp.*``
or ``disparity.*`` (PNG/PGM with scale 1 and 0 = unknown, or PFM, NPZ, NPY in
pixels).  Float ground truth marks unknown pixels as NaN or +-inf.  Positive
disparity means ``x_right = x_left - d``.

A database is one scene folder, or a folder holding scene folders at any
depth (``/work/shared/data`` finds every scene under ``middlebury/``; symlinks
are followed, a folder that is a scene is not searched further), or the
built-in default: the Middlebury motorcycle pair that scikit-image ships (its
unknown disparities are +inf).  Scenes are ordered by folder name, and their
names must be unique.

Tiles are ``tile`` x ``tile`` squares (128 by default, the thesis's size) on a
grid that starts ``search`` pixels from the left border, because the leftmost
``search`` columns of the left view may have no partner in the right view.
Each tile is handed to the matcher with a left margin as wide as the search
range (and a few rows above and below), so that its left columns can be
matched; only the tile itself is scored.  A tile whose ground truth is
unknown on more than 3/4 of its pixels is left out.  Tile ids read
``scene@x,y`` (the tile's top-left pixel) and do not change when other scenes
are added.

``limit`` keeps K tiles: spread evenly over the database order, or, with
``sample_seed``, K tiles drawn at random without replacement by that seed
(kept in database order).  The same seed gives the same tiles in every process.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from stereo.errors import StereoInputError

TILE = 128
PAD_ROWS = 6          # context rows above and below a tile (vertical tolerance + blur)
MIN_KNOWN = 0.25      # a tile needs ground truth on at least this fraction of its pixels
IMAGE_SUFFIXES = (".png", ".pgm", ".ppm", ".pnm", ".bmp", ".tif", ".tiff", ".jpg")
GT_SUFFIXES = (".pfm", ".npz", ".npy", ".png", ".pgm", ".tif", ".tiff")
BUILTIN = "motorcycle"
# Images above this many pixels are refused before they are decoded (a 40-megapixel
# pair decodes to ~1 GB of float32 work buffers).  Override with TEACHER_MAX_PIXELS.
MAX_PIXELS = int(os.environ.get("TEACHER_MAX_PIXELS", 40_000_000))


@dataclass(frozen=True, eq=False)
class Scene:
    """A rectified pair with the left view's ground truth.

    left, right  float32 gray images (H, W), intensities 0-255
    gt           float32 disparity of the left view in pixels, NaN where unknown
    source       where it came from (a folder, or ``skimage`` for the built-in)
    search       search range (pixels): the largest disparity the matcher tries
    """

    name: str
    left: np.ndarray
    right: np.ndarray
    gt: np.ndarray
    source: str
    search: int

    @property
    def shape(self) -> tuple[int, int]:
        return self.left.shape  # type: ignore[return-value]

    @property
    def disparity_range(self) -> tuple[float, float]:
        known = self.gt[np.isfinite(self.gt)]
        return float(known.min()), float(known.max())

    @property
    def known_fraction(self) -> float:
        return float(np.isfinite(self.gt).mean())


@dataclass(frozen=True)
class Tile:
    """One test image: a square of a scene plus the context the matcher gets.

    ``box`` is the crop handed to the matcher, (x0, y0, x1, y1) in scene pixels;
    ``roi`` is the scored tile inside that crop, in crop pixels.
    """

    id: str
    scene: str
    x: int
    y: int
    size: int
    box: tuple[int, int, int, int]
    roi: tuple[int, int, int, int]


@dataclass(frozen=True)
class TileViews:
    """The arrays of one tile: crops of both views and of the ground truth, and the roi."""

    tile: Tile
    left: np.ndarray
    right: np.ndarray
    gt: np.ndarray
    search: int

    @property
    def gt_tile(self) -> np.ndarray:
        x0, y0, x1, y1 = self.tile.roi
        return self.gt[y0:y1, x0:x1]


@dataclass(eq=False)
class Database:
    """Scenes and the tiles cut from them, in a stable order (scene name, row, column)."""

    scenes: tuple[Scene, ...]
    tile_size: int = TILE
    limit: int | None = None
    sample_seed: int | None = None
    tiles: tuple[Tile, ...] = field(init=False)
    _views: dict[str, TileViews] = field(init=False, default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        if self.tile_size < 16:
            raise StereoInputError(f"tile size {self.tile_size} px is too small; use 16 or more")
        names = [s.name for s in self.scenes]
        if len(set(names)) != len(names):
            raise StereoInputError(f"scene names repeat: {sorted(names)}; rename the folders")
        tiles = [t for s in self.scenes for t in tile_scene(s, self.tile_size)]
        if not tiles:
            raise StereoInputError(
                "the database has no tile with enough ground truth; "
                "use a smaller --tile-size or check the scenes' ground truth"
            )
        if self.limit is not None:
            if self.limit < 1:
                raise StereoInputError(f"tile limit {self.limit} must be at least 1")
            if self.limit > len(tiles):
                raise StereoInputError(
                    f"--tiles {self.limit} asks for more tiles than the database has "
                    f"({len(tiles)} of {self.tile_size} px); give at most {len(tiles)}")
        if self.limit is not None and self.limit < len(tiles):
            if self.sample_seed is not None:
                if self.sample_seed < 0:
                    raise StereoInputError(f"tile seed {self.sample_seed} must be >= 0")
                rng = np.random.default_rng(self.sample_seed)
                picks = np.sort(rng.choice(len(tiles), size=self.limit, replace=False))
            else:
                picks = np.unique(np.linspace(0, len(tiles) - 1, self.limit).round().astype(int))
            tiles = [tiles[int(i)] for i in picks]
        self.tiles = tuple(tiles)
        self._scene = {s.name: s for s in self.scenes}
        self._tile = {t.id: t for t in self.tiles}

    @classmethod
    def open(cls, path: str | os.PathLike | None = None, *, tile_size: int = TILE,
             limit: int | None = None, sample_seed: int | None = None) -> Database:
        """The database at ``path`` (a scene folder or a folder of them), or the built-in one."""
        scenes = (builtin_scene(),) if path is None else tuple(load_scenes(path))
        return cls(scenes, tile_size=tile_size, limit=limit, sample_seed=sample_seed)

    def ids(self) -> list[str]:
        return [t.id for t in self.tiles]

    def scene(self, name: str) -> Scene:
        return self._scene[name]

    def tile(self, tile_id: str) -> Tile:
        try:
            return self._tile[tile_id]
        except KeyError:
            raise StereoInputError(
                f"no tile {tile_id!r} in this database (ids look like {self.tiles[0].id!r})"
            ) from None

    def views(self, tile_id: str) -> TileViews:
        """The crops of ``tile_id`` (cached: a tile is cut once per process)."""
        got = self._views.get(tile_id)
        if got is None:
            t = self.tile(tile_id)
            s = self._scene[t.scene]
            x0, y0, x1, y1 = t.box
            got = TileViews(
                t,
                np.ascontiguousarray(s.left[y0:y1, x0:x1]),
                np.ascontiguousarray(s.right[y0:y1, x0:x1]),
                np.ascontiguousarray(s.gt[y0:y1, x0:x1]),
                s.search,
            )
            self._views[tile_id] = got
        return got


def tile_scene(scene: Scene, size: int = TILE) -> list[Tile]:
    """Cut ``scene`` into tiles (see the module docstring for the layout)."""
    h, w = scene.shape
    if w < size or h < size:
        return []
    first = min(scene.search, w - size)
    out = []
    known = np.isfinite(scene.gt)
    for y in range(0, h - size + 1, size):
        for x in range(first, w - size + 1, size):
            if known[y:y + size, x:x + size].mean() < MIN_KNOWN:
                continue
            bx0 = max(0, x - scene.search)
            by0, by1 = max(0, y - PAD_ROWS), min(h, y + size + PAD_ROWS)
            out.append(Tile(
                id=f"{scene.name}@{x},{y}", scene=scene.name, x=x, y=y, size=size,
                box=(bx0, by0, x + size, by1),
                roi=(x - bx0, y - by0, x - bx0 + size, y - by0 + size),
            ))
    return out


# ------------------------------------------------------------------ scenes


def builtin_scene() -> Scene:
    """The Middlebury motorcycle pair shipped with scikit-image (no files needed)."""
    from skimage import data

    left, right, disp = data.stereo_motorcycle()
    gt = np.asarray(disp, dtype=np.float32).copy()
    gt[~np.isfinite(gt)] = np.nan
    return make_scene(BUILTIN, to_gray(left), to_gray(right), gt, source="skimage")


def make_scene(name: str, left: np.ndarray, right: np.ndarray, gt: np.ndarray, *,
               source: str = "memory", search: int | None = None) -> Scene:
    """A scene from arrays (gray or RGB views, disparity in px with NaN = unknown)."""
    left, right = to_gray(left), to_gray(right)
    gt = np.asarray(gt, dtype=np.float32)
    if left.shape != right.shape:
        raise StereoInputError(f"{source}: left view is {_wh(left)}, right view {_wh(right)}; "
                               "give both views of one rectified pair")
    if gt.shape != left.shape:
        raise StereoInputError(f"{source}: ground truth is {_wh(gt)} but the left view is "
                               f"{_wh(left)}; give the left view's disparity at full size")
    known = np.isfinite(gt)
    if not known.any():
        raise StereoInputError(f"{source}: no ground-truth pixel is known; "
                               "check the file and its invalid_value")
    top = float(gt[known].max())
    if float(gt[known].min()) < 0 or top >= left.shape[1] / 2:
        raise StereoInputError(
            f"{source}: ground truth spans {float(gt[known].min()):.1f}..{top:.1f} px on a "
            f"{left.shape[1]}-px-wide image; set gt_scale (disparity = raw / gt_scale) "
            "in meta.json")
    if search is None:
        search = default_search(top)
    return Scene(name, left, right, gt, source, int(search))


def default_search(max_disparity: float) -> int:
    """Search range for a scene: its largest disparity plus 2 px, up to a multiple of 16.

    A multiple of 16 is what OpenCV's SGBM needs, so both matchers of the
    benchmark see the same window and margin.
    """
    return int(16 * math.ceil((max_disparity + 2.0) / 16.0))


def load_scenes(path: str | os.PathLike) -> list[Scene]:
    """The scenes at ``path``: one scene folder, or every scene folder below it (any depth)."""
    root = Path(path)
    if not root.exists():
        raise StereoInputError(f"{root}: no such folder; give a scene folder or a folder of them")
    if not root.is_dir():
        raise StereoInputError(f"{root}: not a folder; give a scene folder or a folder of them")
    if is_scene_folder(root):
        return [load_scene(root)]
    subs = sorted(find_scene_folders(root), key=lambda p: (p.name, str(p)))
    if not subs:
        raise StereoInputError(
            f"{root}: neither a scene folder nor a folder of scene folders; a scene holds "
            "meta.json, or left.png, right.png and gt.pfm/disp.png")
    return [load_scene(p) for p in subs]


MAX_DEPTH = 4  # how far below --db scene folders are looked for


def find_scene_folders(root: Path, depth: int = MAX_DEPTH) -> list[Path]:
    """Every scene folder below ``root`` (not ``root`` itself), a scene's own subfolders skipped.

    Symlinked folders are followed once each (a link cycle is not walked twice).
    """
    out: list[Path] = []
    seen: set[str] = set()

    def walk(folder: Path, left: int) -> None:
        try:
            real = os.path.realpath(folder)
            if real in seen:
                return
            seen.add(real)
            children = sorted(p for p in folder.iterdir() if p.is_dir())
        except OSError:
            return
        for child in children:
            if is_scene_folder(child):
                out.append(child)
            elif left > 1 and not child.name.startswith("."):
                walk(child, left - 1)

    walk(root, depth)
    return out


def is_scene_folder(folder: Path) -> bool:
    return (folder / "meta.json").is_file() or _find(folder, ("left",), IMAGE_SUFFIXES) is not None


def load_scene(folder: str | os.PathLike) -> Scene:
    """Read one scene folder (see the module docstring for its format)."""
    folder = Path(folder)
    meta_path = folder / "meta.json"
    meta = read_meta(meta_path) if meta_path.is_file() else {}
    files = meta.get("files") or {}
    left = _resolve(folder, files.get("left"), ("left",), IMAGE_SUFFIXES, "left view")
    right = _resolve(folder, files.get("right"), ("right",), IMAGE_SUFFIXES, "right view")
    gt_path = _resolve(folder, files.get("gt_left"), ("gt", "gt_left", "disp", "disparity"),
                       GT_SUFFIXES, "ground truth")
    scale = meta.get("gt_scale", 1)
    lv, rv = read_image(left), read_image(right)
    if lv.shape != rv.shape:
        raise StereoInputError(f"{right}: right view is {_wh(rv)} but {left.name} is {_wh(lv)}; "
                               "give both views of one rectified pair")
    gt = read_disparity(gt_path, scale=scale, invalid=meta.get("invalid_value", "auto"))
    if gt.shape != lv.shape:
        raise StereoInputError(f"{gt_path}: ground truth is {_wh(gt)} but {left.name} is "
                               f"{_wh(lv)}; give the left view's disparity at full size")
    if not np.isfinite(gt).any():
        raise StereoInputError(f"{gt_path}: no ground-truth pixel is known; check the file "
                               "and invalid_value in meta.json")
    search = meta.get("search")
    if search is not None and search >= lv.shape[1]:
        raise StereoInputError(f"{meta_path}: search {search} px is not below the image width "
                               f"{lv.shape[1]} px; give the scene's disparity range")
    return make_scene(folder.name, lv, rv, gt, source=str(gt_path),
                      search=int(search) if search is not None else None)


# A meta.json is a few lines; anything far larger is not one.
META_MAX_BYTES = 1 << 20
META_KEYS = {"files": "an object naming left, right and gt_left",
             "gt_scale": "a positive number", "invalid_value": "a number or \"auto\"",
             "search": "a whole number of pixels >= 1"}


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def read_meta(meta_path: Path) -> dict:
    """A scene's meta.json, checked: each known key of the right type and in its domain.

    Raises StereoInputError with one line naming the file, the key and what it must be.
    """
    try:
        size = meta_path.stat().st_size
        if size > META_MAX_BYTES:
            raise StereoInputError(f"{meta_path}: {size:,} bytes is not a meta.json (at most "
                                   f"{META_MAX_BYTES:,}); fix or remove it")
        text = meta_path.read_bytes().decode("utf-8-sig")
        meta = json.loads(text)
    except StereoInputError:
        raise
    except RecursionError:
        raise StereoInputError(f"{meta_path}: nested too deeply to be a meta.json; fix or "
                               "remove it") from None
    except UnicodeDecodeError:
        raise StereoInputError(f"{meta_path}: not UTF-8 text; fix or remove it") from None
    except OSError as exc:
        raise StereoInputError(f"{meta_path}: cannot read it ({exc.strerror}); check its "
                               "permissions") from None
    except ValueError as exc:
        raise StereoInputError(f"{meta_path}: not valid JSON ({str(exc).splitlines()[0]}); "
                               "fix or remove it") from None
    if not isinstance(meta, dict):
        raise StereoInputError(f"{meta_path}: must hold a JSON object such as "
                               '{"files": {"left": "left.png", ...}}, not a '
                               f"{type(meta).__name__}")

    def bad(key: str) -> StereoInputError:
        shown = repr(meta[key])
        shown = shown if len(shown) <= 40 else shown[:37] + "..."
        return StereoInputError(f"{meta_path}: {key} {shown} must be {META_KEYS[key]}; "
                                "fix meta.json")

    files = meta.get("files")
    if files is not None:
        if not isinstance(files, dict):
            raise bad("files")
        for role in ("left", "right", "gt_left"):
            name = files.get(role)
            if name is None:
                continue
            if not isinstance(name, str) or not name.strip() or "\0" in name:
                shown = repr(name) if len(repr(name)) <= 40 else repr(name)[:37] + "..."
                raise StereoInputError(f"{meta_path}: files.{role} {shown} must be a file "
                                       "name in the scene folder; fix meta.json")
    if "gt_scale" in meta:
        scale = meta["gt_scale"]
        if not (_number(scale) and math.isfinite(scale) and scale > 0):
            raise StereoInputError(f"{meta_path}: gt_scale {scale!r:.40} must be a positive "
                                   "number (disparity = raw / gt_scale); fix meta.json")
        if scale > 1e6 or scale < 1e-6:
            raise StereoInputError(f"{meta_path}: gt_scale {scale!r:.40} is absurd (give "
                                   "disparity = raw / gt_scale, e.g. 1, 4 or 256); fix meta.json")
    if "invalid_value" in meta:
        code = meta["invalid_value"]
        if not (code == "auto" or code is None or (_number(code) and math.isfinite(code))):
            raise bad("invalid_value")
    if meta.get("search") is not None:
        search = meta["search"]
        if not (_number(search) and math.isfinite(search) and search == int(search)
                and search >= 1):
            raise bad("search")
    return meta


# ----------------------------------------------------------------- readers


def to_gray(image: np.ndarray) -> np.ndarray:
    """Float32 gray (H, W) from gray, RGB or RGBA; intensities kept 0-255."""
    arr = np.asarray(image)
    if arr.ndim == 3:
        arr = cv2.cvtColor(np.ascontiguousarray(arr[..., :3]), cv2.COLOR_RGB2GRAY)
    return np.ascontiguousarray(arr, dtype=np.float32)


def header_size(path: Path) -> tuple[int, int] | None:
    """(width, height) read from a PNG or PNM header without decoding, or None."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(64)
    except OSError as exc:
        raise StereoInputError(f"{path}: cannot read the file ({exc.strerror}); "
                               "check the path and permissions") from None
    if head.startswith(b"\x89PNG\r\n\x1a\n") and len(head) >= 24:
        return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    if head[:1] == b"P" and head[1:2] in b"123456":
        fields = []
        for line in head[2:].split(b"\n"):
            line = line.split(b"#")[0]
            fields.extend(line.split())
            if len(fields) >= 2:
                break
        try:
            return int(fields[0]), int(fields[1])
        except (IndexError, ValueError):
            return None
    return None


def check_size(path: Path, max_pixels: int | None = None) -> None:
    """Refuse an image above ``max_pixels`` before decoding it; refuse empty files."""
    limit = MAX_PIXELS if max_pixels is None else max_pixels
    try:
        if path.stat().st_size == 0:
            raise StereoInputError(f"{path}: the file is empty (0 bytes); give a real image")
    except OSError as exc:
        raise StereoInputError(f"{path}: cannot read the file ({exc.strerror}); "
                               "check the path and permissions") from None
    size = header_size(path)
    if size is not None and size[0] * size[1] > limit:
        raise StereoInputError(
            f"{path}: {size[0]}x{size[1]} is {size[0] * size[1]:,} pixels, above the limit of "
            f"{limit:,}; crop or downscale it, or raise TEACHER_MAX_PIXELS"
        )


def imread_quiet(path: Path) -> np.ndarray | None:
    """``cv2.imread`` with the decoder's own messages caught.

    libpng and libjpeg print to the process's stderr when a file is damaged, and
    may still hand back half an image.  Their words become the one line of a
    StereoInputError naming the file; nothing else reaches the terminal.
    """
    import sys
    import tempfile

    try:
        sys.stderr.flush()
    except (AttributeError, ValueError, OSError):
        pass
    with tempfile.TemporaryFile() as tmp:
        try:
            saved = os.dup(2)
        except OSError:
            return cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        try:
            os.dup2(tmp.fileno(), 2)
            img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        tmp.seek(0)
        said = tmp.read(4096).decode("utf-8", "replace").strip()
    if said:
        first = " ".join(said.splitlines()[0].split())[:120]
        raise StereoInputError(f"{path}: the image is damaged (the decoder says: {first}); "
                               "give an intact file")
    return img


def read_image(path: Path) -> np.ndarray:
    """A view as float32 gray, 0-255 (16-bit images are scaled down)."""
    check_size(path)
    img = imread_quiet(path)
    if img is None or img.size == 0:
        raise StereoInputError(f"{path}: cannot read the image; give a PNG/PGM/PPM file")
    if img.ndim == 3:
        img = cv2.cvtColor(img[..., :3], cv2.COLOR_BGR2GRAY) if img.dtype == np.uint8 else \
            cv2.cvtColor(img[..., :3].astype(np.float32), cv2.COLOR_BGR2GRAY)
    out = img.astype(np.float32)
    if img.dtype == np.uint16:
        out /= 257.0
    return out


def read_disparity(path: Path, *, scale: float = 1.0, invalid: object = "auto") -> np.ndarray:
    """Ground truth in pixels (raw / ``scale``), NaN where unknown.

    ``invalid`` is the raw value meaning unknown; ``"auto"`` means 0 for integer
    images and none for float files (whose NaN/inf are always unknown).
    """
    suffix = path.suffix.lower()
    try:
        if suffix == ".pfm":
            raw = read_pfm(path)
        elif suffix in (".npz", ".npy"):
            raw = _read_numpy(path)
        else:
            check_size(path)
            raw = imread_quiet(path)
            if raw is None:
                raise StereoInputError(f"{path}: cannot read the ground truth; "
                                       "give a PNG/PGM/PFM/NPZ file")
    except StereoInputError:
        raise
    except (OSError, ValueError) as exc:
        raise StereoInputError(f"{path}: cannot read the ground truth ({exc}); "
                               "give a PNG/PGM/PFM/NPZ file") from None
    if raw.ndim == 3:
        raw = raw[..., 0]
    if raw.ndim != 2:
        raise StereoInputError(f"{path}: ground truth must be a 2-D array, got shape {raw.shape}")
    integer = np.issubdtype(raw.dtype, np.integer)
    gt = raw.astype(np.float32)
    code = (0 if integer else None) if invalid == "auto" else invalid
    unknown = ~np.isfinite(gt)
    if code is not None:
        unknown |= raw == code
    gt /= np.float32(scale)
    gt[unknown] = np.nan
    return gt


def read_pfm(path: Path) -> np.ndarray:
    """A Portable Float Map (``Pf`` gray or ``PF`` colour, first channel), top row first."""
    with open(path, "rb") as fh:
        kind = fh.readline().strip()
        if kind not in (b"Pf", b"PF"):
            raise StereoInputError(f"{path}: not a PFM file (header {kind[:8]!r})")
        dims = fh.readline().split()
        while len(dims) < 2:
            dims += fh.readline().split()
        w, h = int(dims[0]), int(dims[1])
        scale = float(fh.readline().strip())
        data = np.fromfile(fh, dtype="<f4" if scale < 0 else ">f4")
    chans = 3 if kind == b"PF" else 1
    if data.size != w * h * chans:
        raise StereoInputError(f"{path}: PFM holds {data.size} values, expected {w * h * chans}")
    arr = data.reshape(h, w, chans)[..., 0]
    return np.flipud(arr).astype(np.float32)


def _read_numpy(path: Path) -> np.ndarray:
    if path.suffix.lower() == ".npy":
        return np.load(path, allow_pickle=False)
    with np.load(path, allow_pickle=False) as z:
        for key in ("disparity", "gt", "gt_left", "disp"):
            if key in z.files:
                return z[key]
        if len(z.files) == 1:
            return z[z.files[0]]
        raise StereoInputError(f"{path}: holds {z.files}; name the array 'disparity'")


def _resolve(folder: Path, given: str | None, stems: Sequence[str], suffixes: Iterable[str],
             what: str) -> Path:
    if given:
        p = folder / given
        if not p.is_file():
            raise StereoInputError(f"{p}: {what} named in meta.json does not exist; "
                                   "fix 'files' in meta.json")
        return p
    found = _find(folder, stems, suffixes)
    if found is None:
        raise StereoInputError(f"{folder}: no {what} ({'/'.join(stems)}.png etc.); add it or "
                               "name it in meta.json 'files'")
    return found


def _find(folder: Path, stems: Sequence[str], suffixes: Iterable[str]) -> Path | None:
    for stem in stems:
        for suf in suffixes:
            p = folder / f"{stem}{suf}"
            if p.is_file():
                return p
    return None


def _wh(a: np.ndarray) -> str:
    return f"{a.shape[1]}x{a.shape[0]}"
