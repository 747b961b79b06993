"""The parameter space an algorithm is tuned in, independent of the algorithm.

An algorithm describes its own space: parameters repeated once per channel
(for the edgel stereo matcher: blur width, low and high hysteresis thresholds,
table 5.1), how many channels a candidate may have, and parameters that occur
once per candidate.  Everything TEACHER does with candidates — read and write
the candidate string, measure distance, find neighbourhoods, build and apply
transforms, ask whether a region is still unexplored — is defined here on any
such description, which is what lets a user tune an algorithm of their own.

A point in the space is a :class:`Params`: a tuple of channels (each a tuple of
floats in the order of ``ParameterSpace.channel``) and a tuple of shared values.
The text form is the thesis's: values of a channel joined by ``-``, channels by
``/`` (``2.4-2.0-5.0/1.7-2.0-5.0``), shared values after ``:`` as
``name=value`` pairs (``1.3-2.0-5.0:window=60``).  A shared parameter left out
of the text takes its default.

Besides plain floats and integers a parameter may be on a log scale (held in
decades, so steps and distances are relative: ``Parameter.log_scale``) or
categorical (held as the index of its choice, written as the choice's name:
``Parameter.categorical``); ranges may be negative (``2.0--1.5-3`` holds -1.5).
``ParameterSpace.by_name`` gives a point as the algorithm sees it, name ->
value, and ``to_dict``/``from_dict`` store a space with a run.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from knowledge_base.errors import UsageError


class SpaceError(UsageError, ValueError):
    """A candidate or parameter value that does not belong to the space."""


@dataclass(frozen=True)
class Parameter:
    """One tunable parameter.

    ``resolution`` is the smallest change that matters; values are rounded to
    it, so two candidates closer than that are the same candidate.  ``scale``
    is the size of a meaningful step (default a tenth of the range): distances
    and transform magnitudes are measured in scales, so that a blur width and
    a threshold weigh alike.
    """

    name: str
    low: float
    high: float
    unit: str = ""
    integer: bool = False
    resolution: float = 0.1
    default: float | None = None
    doc: str = ""
    scale: float | None = None
    # log: low, high, default and every value are decades (log10 of the value the
    # algorithm sees); choices: the value is the index of the choice.
    log: bool = False
    choices: tuple[str, ...] = ()

    @classmethod
    def log_scale(cls, name: str, low: float, high: float, *, default: float | None = None,
                  resolution: float | None = None, **kw) -> Parameter:
        """A positive parameter tuned by its order of magnitude (``low``, ``high`` > 0)."""
        if not (low > 0 and high > 0):
            raise SpaceError(f"parameter {name}: a log-scale range must be positive, "
                             f"not {low:g}..{high:g}")
        lo, hi = math.log10(low), math.log10(high)
        res = resolution or 10.0 ** math.floor(math.log10((hi - lo) / 1000))
        return cls(name, lo, hi, resolution=res, log=True,
                   default=None if default is None else math.log10(default), **kw)

    @classmethod
    def categorical(cls, name: str, choices: Sequence[str], *, default: str | None = None,
                    **kw) -> Parameter:
        """A parameter taking one of ``choices`` (names), moved as an ordered index."""
        names = tuple(str(c) for c in choices)
        if len(names) < 2:
            raise SpaceError(f"parameter {name}: give at least two choices")
        for c in names:
            if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_.]*", c):
                raise SpaceError(f"parameter {name}: choice {c!r} must be a name "
                                 "(letters, digits, _ and .)")
        if len(set(names)) != len(names):
            raise SpaceError(f"parameter {name}: choices repeat")
        if default is not None and default not in names:
            raise SpaceError(f"parameter {name}: default {default!r} is not a choice")
        return cls(name, 0.0, float(len(names) - 1), integer=True, resolution=1.0, scale=1.0,
                   choices=names, default=None if default is None else float(names.index(default)),
                   **kw)

    def __post_init__(self) -> None:
        object.__setattr__(self, "choices", tuple(self.choices))
        if not self.name or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", self.name):
            raise SpaceError(f"parameter name {self.name!r} must be an identifier")
        if not (math.isfinite(self.low) and math.isfinite(self.high)) or self.low >= self.high:
            raise SpaceError(f"parameter {self.name}: range {self.low}..{self.high} is empty")
        if self.resolution <= 0:
            raise SpaceError(f"parameter {self.name}: resolution must be positive")
        if self.integer and self.resolution < 1:
            object.__setattr__(self, "resolution", 1.0)
        if self.scale is None:
            object.__setattr__(self, "scale", self.span / 10)
        elif self.scale <= 0:
            raise SpaceError(f"parameter {self.name}: scale must be positive")
        # Held once (not fields): quantise runs for every value of every point made.
        object.__setattr__(self, "_decimals", 0 if self.integer else
                           max(0, -math.floor(math.log10(self.resolution) + 1e-9)))
        object.__setattr__(self, "_bounds", (self.low - 1e-9, self.high + 1e-9))

    @property
    def span(self) -> float:
        return self.high - self.low

    @property
    def decimals(self) -> int:
        return self._decimals

    def quantise(self, value: float) -> float:
        """Round ``value`` to the parameter's resolution (no clipping)."""
        res = self.resolution
        return float(round(round(value / res) * res, self._decimals)) + 0.0  # no "-0.0"

    def fits(self, value: float) -> bool:
        """``check`` would accept ``value`` (finite, within the range)."""
        lo, hi = self._bounds
        return lo <= value <= hi

    def clip(self, value: float) -> float:
        return min(self.high, max(self.low, value))

    def check(self, value: float, where: str = "") -> float:
        if not math.isfinite(value):
            raise SpaceError(f"{where}{self.name} = {value} is not a number")
        if value < self.low - 1e-9 or value > self.high + 1e-9:
            unit = f" {self.unit}" if self.unit else ""
            if self.choices:
                raise SpaceError(f"{where}{self.name}: choice {value:g} is not one of 0.."
                                 f"{self.high:g} ({', '.join(self.choices)})")
            shown = (lambda v: f"{10.0 ** v:g}") if self.log else (lambda v: f"{v:g}")
            raise SpaceError(
                f"{where}{self.name} = {shown(value)} is outside "
                f"{shown(self.low)}..{shown(self.high)}{unit}"
            )
        return self.quantise(value)

    def text(self, value: float) -> str:
        if self.choices:
            return self.choices[int(round(min(max(value, self.low), self.high)))]
        if self.log:
            return _positional(10.0 ** value, self._digits)
        return f"{value:.{self._decimals}f}"

    @property
    def _digits(self) -> int:
        # Significant digits that tell two values one resolution step apart.
        return max(4, math.ceil(-math.log10(10.0 ** self.resolution - 1)) + 2)

    def from_text(self, text: str) -> float:
        """The value a field of a candidate string writes (a choice's name, a number)."""
        t = text.strip()
        if self.choices and t in self.choices:
            return float(self.choices.index(t))
        value = float(t)  # ValueError for anything else
        if self.log:
            if value <= 0:
                raise ValueError(f"{self.name} = {t}: a log-scale value must be positive")
            return math.log10(value)
        return value

    def to_internal(self, value) -> float:
        """The value the algorithm sees (a choice, a number) as the space holds it."""
        if self.choices:
            if isinstance(value, str):
                if value not in self.choices:
                    raise SpaceError(f"{self.name} = {value!r} is not one of "
                                     f"{', '.join(self.choices)}")
                return float(self.choices.index(value))
            return float(value)
        if self.log:
            v = float(value)
            if v <= 0:
                raise SpaceError(f"{self.name} = {v:g}: a log-scale value must be positive")
            return math.log10(v)
        return float(value)

    def to_user(self, value: float):
        """The value the algorithm sees: a choice's name, an int, or a float."""
        if self.choices:
            return self.choices[int(round(value))]
        if self.integer:
            return int(round(value))
        if self.log:
            return float(_positional(10.0 ** value, self._digits))
        return float(value)


def _positional(x: float, digits: int) -> str:
    """``x`` to ``digits`` significant digits without an exponent (no ``-`` in ``1e-05``)."""
    if x == 0 or not math.isfinite(x):
        return f"{x:g}"
    decimals = max(0, digits - 1 - math.floor(math.log10(abs(x))))
    out = f"{x:.{decimals}f}"
    return out.rstrip("0").rstrip(".") if "." in out else out


# A field separator is a '-' that follows a value; a '-' after '/', '-' or the
# start is a minus sign (``2.0--1.5-3`` is 2.0, -1.5, 3).
_FIELD_SEP = re.compile(r"(?<=[0-9A-Za-z_.])-")


@dataclass(frozen=True, order=True)
class Params:
    """A point of a parameter space: channel values and shared values."""

    channels: tuple[tuple[float, ...], ...]
    shared: tuple[float, ...] = ()

    @property
    def n_channels(self) -> int:
        return len(self.channels)

    def __hash__(self) -> int:
        # The dataclass's own hash (of its fields' tuple), kept once computed: a point is
        # hashed whenever a fact holding it is (engine/inference/rete.py), and a tuple
        # does not keep its hash.  Not pickled (a str's hash differs between processes).
        h = self.__dict__.get("_hash")
        if h is None:
            h = hash((self.channels, self.shared))
            object.__setattr__(self, "_hash", h)
        return h

    def __getstate__(self):
        d = self.__dict__
        return d if "_hash" not in d else {k: v for k, v in d.items() if k != "_hash"}


@dataclass(frozen=True)
class Transform:
    """A change between two parameter sets of the same channel count.

    ``channels[k][j]`` is the change of the j-th channel parameter of channel k;
    ``shared[j]`` the change of the j-th shared parameter.
    """

    channels: tuple[tuple[float, ...], ...]
    shared: tuple[float, ...] = ()

    def scaled(self, factor: float) -> Transform:
        return Transform(
            tuple(tuple(v * factor for v in ch) for ch in self.channels),
            tuple(v * factor for v in self.shared),
        )

    def compose(self, other: Transform) -> Transform:
        if len(self.channels) != len(other.channels):
            raise SpaceError("cannot compose transforms of different channel counts")
        return Transform(
            tuple(tuple(a + b for a, b in zip(x, y)) for x, y in zip(self.channels, other.channels)),
            tuple(a + b for a, b in zip(self.shared, other.shared)),
        )

    def with_channel(self, k: int, values: Sequence[float]) -> Transform:
        chans = list(self.channels)
        chans[k] = tuple(values)
        return Transform(tuple(chans), self.shared)

    def is_zero(self) -> bool:
        return all(v == 0 for ch in self.channels for v in ch) and all(v == 0 for v in self.shared)

    def text(self) -> str:
        body = "/".join(",".join(f"{v:+g}" for v in ch) for ch in self.channels)
        if any(self.shared):
            body += ":" + ",".join(f"{v:+g}" for v in self.shared)
        return "T(" + body + ")"


@dataclass(frozen=True)
class ParameterSpace:
    """An algorithm's description of what can be tuned.

    ``ordered`` lists pairs of channel-parameter names (a, b) that must hold
    a <= b within every channel (the low threshold may not exceed the high one).
    ``named`` maps names such as ``seed5`` to candidate strings.
    """

    name: str
    channel: tuple[Parameter, ...]
    min_channels: int = 1
    max_channels: int = 1
    shared: tuple[Parameter, ...] = ()
    ordered: tuple[tuple[str, str], ...] = ()
    named: Mapping[str, str] = field(default_factory=dict)
    doc: str = ""

    def __post_init__(self) -> None:
        if not self.channel and not self.shared:
            raise SpaceError(f"space {self.name!r} has no parameters")
        if self.channel and not (1 <= self.min_channels <= self.max_channels):
            raise SpaceError(f"space {self.name!r}: channel counts must satisfy 1 <= min <= max")
        if not self.channel:
            object.__setattr__(self, "min_channels", 0)
            object.__setattr__(self, "max_channels", 0)
        names = [p.name for p in self.channel] + [p.name for p in self.shared]
        if len(set(names)) != len(names):
            raise SpaceError(f"space {self.name!r}: parameter names repeat")
        index = {p.name: i for i, p in enumerate(self.channel)}
        for a, b in self.ordered:
            if a not in index or b not in index:
                raise SpaceError(f"space {self.name!r}: ordered pair ({a}, {b}) names no parameter")
        # Held once (not fields): check and repair run for every point made.
        object.__setattr__(self, "_index", index)
        object.__setattr__(self, "_pairs", tuple((index[a], index[b]) for a, b in self.ordered))
        object.__setattr__(self, "_scales", tuple(p.scale for p in self.channel))
        object.__setattr__(self, "_shared_scales", tuple(p.scale for p in self.shared))

    # ----------------------------------------------------------------- text

    def parse(self, text: str) -> Params:
        """Read a candidate string (or a name from ``named``) into a point.

        Raises SpaceError with a message that names the offending part.
        """
        raw = text.strip()
        if raw in self.named:
            return self.parse(self.named[raw])
        if not raw:
            raise SpaceError("empty candidate string")
        body, _, suffix = raw.partition(":")
        channels: list[tuple[float, ...]] = []
        if self.channel:
            if not body.strip():
                raise SpaceError(f"candidate {raw!r} has no channels")
            parts = body.split("/")
            for k, part in enumerate(parts, 1):
                fields = _FIELD_SEP.split(part.strip()) if part.strip() else []
                if len(fields) != len(self.channel):
                    want = "-".join(p.name for p in self.channel)
                    raise SpaceError(
                        f"candidate {raw!r}: channel {k} is {part.strip()!r}, expected {want}"
                    )
                try:
                    values = [p.from_text(f) for p, f in zip(self.channel, fields)]
                except ValueError:
                    raise SpaceError(
                        f"candidate {raw!r}: channel {k} ({part.strip()!r}) holds a non-number"
                    ) from None
                channels.append(tuple(values))
        elif body.strip():
            raise SpaceError(f"candidate {raw!r}: space {self.name} has no channels")
        shared = self._parse_shared(raw, suffix) if self.shared else ()
        if suffix.strip() and not self.shared:
            raise SpaceError(f"candidate {raw!r}: space {self.name} has no shared parameters")
        return self.check(Params(tuple(channels), shared))

    def _parse_shared(self, raw: str, suffix: str) -> tuple[float, ...]:
        given: dict[str, float] = {}
        for item in filter(None, (s.strip() for s in suffix.split(","))):
            key, eq, value = item.partition("=")
            if not eq or key.strip() not in {p.name for p in self.shared}:
                names = ", ".join(p.name for p in self.shared)
                raise SpaceError(f"candidate {raw!r}: {item!r} is not name=value with name in {names}")
            try:
                param = next(p for p in self.shared if p.name == key.strip())
                given[key.strip()] = param.from_text(value)
            except ValueError:
                raise SpaceError(f"candidate {raw!r}: {item!r} holds a non-number") from None
        values = []
        for p in self.shared:
            if p.name in given:
                values.append(given[p.name])
            elif p.default is not None:
                values.append(p.default)
            else:
                raise SpaceError(f"candidate {raw!r}: shared parameter {p.name} is missing")
        return tuple(values)

    def format(self, params: Params) -> str:
        """The candidate string of ``params``; ``parse(format(p)) == p``."""
        body = "/".join(
            "-".join(p.text(v) for p, v in zip(self.channel, ch)) for ch in params.channels
        )
        extra = [
            f"{p.name}={p.text(v)}"
            for p, v in zip(self.shared, params.shared)
            if p.default is None or p.quantise(v) != p.quantise(p.default)
        ]
        return body + (":" + ",".join(extra) if extra else "")

    # ------------------------------------------------------------ by name

    def by_name(self, params: Params) -> dict:
        """``params`` as the algorithm sees them, name -> value.

        One channel at most: a flat mapping.  Several channels: ``channels``, a
        list of one mapping per channel (first = coarsest), beside the shared values.
        """
        out: dict = {}
        chans = [{p.name: p.to_user(v) for p, v in zip(self.channel, ch)}
                 for ch in params.channels]
        if self.max_channels <= 1:
            for ch in chans:
                out.update(ch)
        else:
            out["channels"] = chans
        out.update({p.name: p.to_user(v) for p, v in zip(self.shared, params.shared)})
        return out

    def named_text(self, params: Params) -> str:
        """``name=value`` pairs of ``params``; channels joined by `` / ``."""
        def pairs(ps, vs):
            return " ".join(f"{p.name}={p.text(v)}" for p, v in zip(ps, vs))
        body = " / ".join(pairs(self.channel, ch) for ch in params.channels)
        shared = pairs(self.shared, params.shared)
        return " ; ".join(x for x in (body, shared) if x)

    def to_dict(self) -> dict:
        """A JSON-able description of the space (``from_dict`` reads it back)."""
        return {
            "name": self.name, "min_channels": self.min_channels,
            "max_channels": self.max_channels, "doc": self.doc,
            "channel": [dataclasses.asdict(p) for p in self.channel],
            "shared": [dataclasses.asdict(p) for p in self.shared],
            "ordered": [list(x) for x in self.ordered], "named": dict(self.named),
        }

    @classmethod
    def from_dict(cls, d: Mapping) -> ParameterSpace:
        def param(x):
            x = dict(x)
            x["choices"] = tuple(x.get("choices") or ())
            return Parameter(**x)
        return cls(name=d["name"], channel=tuple(param(x) for x in d.get("channel", ())),
                   min_channels=int(d.get("min_channels", 1)),
                   max_channels=int(d.get("max_channels", 1)),
                   shared=tuple(param(x) for x in d.get("shared", ())),
                   ordered=tuple(tuple(x) for x in d.get("ordered", ())),
                   named=dict(d.get("named", {})), doc=d.get("doc", ""))

    # ------------------------------------------------------------ validity

    def check(self, params: Params) -> Params:
        """Validate and quantise ``params``; raise SpaceError naming the problem."""
        n = len(params.channels)
        if self.channel and not (self.min_channels <= n <= self.max_channels):
            raise SpaceError(
                f"{n} channels: a candidate of {self.name} has "
                f"{self.min_channels}..{self.max_channels} channels"
            )
        chans = []
        channel = self.channel
        for k, ch in enumerate(params.channels, 1):
            if len(ch) != len(channel):
                raise SpaceError(f"channel {k} has {len(ch)} values, expected {len(channel)}")
            # Parameter.check's test inline; a value it refuses goes through it for the error.
            vals = tuple(p.quantise(v) if p.fits(v) else p.check(v, f"channel {k}: ")
                         for p, v in zip(channel, ch))
            for (ia, ib), (a, b) in zip(self._pairs, self.ordered):
                if vals[ia] > vals[ib]:
                    raise SpaceError(f"channel {k}: {a} {vals[ia]:g} is above {b} {vals[ib]:g}")
            chans.append(vals)
        if len(params.shared) != len(self.shared):
            raise SpaceError(f"expected {len(self.shared)} shared values, got {len(params.shared)}")
        shared = tuple(p.check(v, "") for p, v in zip(self.shared, params.shared))
        return Params(tuple(chans), shared)

    def repair(self, params: Params) -> Params:
        """Clip and quantise into the space, restoring the ordered pairs."""
        chans = []
        channel = self.channel
        for ch in params.channels:
            vals = [p.quantise(min(p.high, max(p.low, v))) for p, v in zip(channel, ch)]
            for ia, ib in self._pairs:
                if vals[ia] > vals[ib]:
                    mid = (vals[ia] + vals[ib]) / 2
                    vals[ia] = channel[ia].quantise(mid)
                    vals[ib] = channel[ib].quantise(max(mid, vals[ia]))
            chans.append(tuple(vals))
        shared = tuple(p.quantise(p.clip(v)) for p, v in zip(self.shared, params.shared))
        return Params(tuple(chans), shared)

    # ------------------------------------------------------------ geometry

    def vector(self, params: Params) -> list[float]:
        """Normalised coordinates: every parameter divided by its scale."""
        scales = self._scales
        out = [v / s for ch in params.channels for s, v in zip(scales, ch)]
        if params.shared:
            out += [v / s for s, v in zip(self._shared_scales, params.shared)]
        return out

    def distance(self, a: Params, b: Params) -> float:
        """Normalised Euclidean distance; infinite across channel counts."""
        if len(a.channels) != len(b.channels):
            return math.inf
        va, vb = self.vector(a), self.vector(b)
        return math.sqrt(sum([(x - y) ** 2 for x, y in zip(va, vb)]))

    def transform(self, a: Params, b: Params) -> Transform:
        """The transform that takes ``a`` to ``b`` (same channel count)."""
        if a.n_channels != b.n_channels:
            raise SpaceError("a transform joins candidates of the same channel count")
        return Transform(
            tuple(tuple(y - x for x, y in zip(ca, cb)) for ca, cb in zip(a.channels, b.channels)),
            tuple(y - x for x, y in zip(a.shared, b.shared)),
        )

    def apply(self, params: Params, t: Transform) -> Params | None:
        """``params`` moved by ``t``, repaired into the space; None if nothing moved."""
        if len(t.channels) != params.n_channels:
            raise SpaceError("transform and candidate differ in channel count")
        moved = Params(
            tuple(tuple(v + d for v, d in zip(ch, dt)) for ch, dt in zip(params.channels, t.channels)),
            tuple(v + d for v, d in zip(params.shared, t.shared)) if t.shared else params.shared,
        )
        moved = self.repair(moved)
        return None if moved == params else moved

    def magnitude(self, t: Transform) -> float:
        return math.sqrt(sum(v * v for v in self._tvector(t)))

    def channel_magnitude(self, deltas: Sequence[float]) -> float:
        return math.sqrt(sum((d / p.scale) ** 2 for p, d in zip(self.channel, deltas)))

    def neighbours(self, centre: Params, others: Iterable[Params], radius: float) -> list[Params]:
        """Points of ``others`` with the same channel count within ``radius``."""
        return [
            o for o in others if o != centre and self.distance(centre, o) <= radius
        ]

    def in_direction(
        self, origin: Params, t: Transform, others: Iterable[Params], *, reach: float = 1.5,
        cone: float = 0.9,
    ) -> list[Params]:
        """Candidates lying along ``t`` from ``origin``.

        A candidate is in the direction when the cosine between ``t`` and the
        step to it is at least ``cone`` and it lies no further than ``reach``
        times the transform's length.
        """
        if isinstance(others, PointSet) and others.space is self:
            return others.in_direction(origin, t, reach=reach, cone=cone)
        tv = self._tvector(t)
        tlen = math.sqrt(sum(v * v for v in tv))
        if tlen == 0:
            return []
        hits = []
        ov = self.vector(origin)
        for o in others:
            if o.n_channels != origin.n_channels or o == origin:
                continue
            step = [b - a for a, b in zip(ov, self.vector(o))]
            slen = math.sqrt(sum(v * v for v in step))
            if slen == 0 or slen > reach * tlen:
                continue
            cos = sum(a * b for a, b in zip(step, tv)) / (slen * tlen)
            if cos >= cone:
                hits.append(o)
        return hits

    def unexplored(self, point: Params, others: Iterable[Params], radius: float) -> bool:
        """True when no candidate of ``others`` lies within ``radius`` of ``point``."""
        if isinstance(others, PointSet) and others.space is self:
            return others.unexplored(point, radius)
        return all(self.distance(point, o) > radius for o in others)

    def _tvector(self, t: Transform) -> list[float]:
        out = [d / p.scale for ch in t.channels for p, d in zip(self.channel, ch)]
        out += [d / p.scale for p, d in zip(self.shared, t.shared)]
        return out


# A distance computed from the matrix (squares as x * x) and the one
# ParameterSpace.distance computes (squares as x ** 2, the C library's pow, which
# differs from x * x in the last bit now and then) agree to ~1e-15 relative; one
# within this margin of a radius is computed again the scalar way, so every
# comparison and every distance handed out is exactly ParameterSpace.distance's.
_MARGIN = 1e-9


class PointSet(Sequence):
    """Points of one space in the order they were added, with their normalised
    coordinates (``ParameterSpace.vector``) held as one numpy matrix per channel
    count, so that "which points lie within r of p" costs one array pass instead of
    a Python loop over every point.  Answers are exactly those of the space's
    scalar methods (``distance``, ``unexplored``, ``in_direction``).

    A point has a key (a candidate's cid, say) and may be taken out and put back
    under its key (a fact change retracts and declares again) without losing its
    place.  As a sequence it holds the points present, in order, each once per key.
    """

    def __init__(self, space: ParameterSpace, points: Iterable[Params] = ()) -> None:
        self.space = space
        self._slot: dict = {}                        # key -> slot
        self._keys: list = []                        # slot -> key
        self._points: list[Params | None] = []       # slot -> point (None: taken out)
        self._stored: list[Params | None] = []       # slot -> the point its row holds
        self._row: list[tuple[int, int] | None] = []  # slot -> (channel count, row)
        self._count: dict[Params, int] = {}          # point -> present slots holding it
        self._present = 0
        # channel count -> [matrix (capacity x dim), slot of each row, rows used, present]
        self._blocks: dict[int, list] = {}
        for i, p in enumerate(points):
            self.put(i, p)

    # ----------------------------------------------------------- sequence

    def __len__(self) -> int:
        return self._present

    def __iter__(self) -> Iterator[Params]:
        return (p for p in self._points if p is not None)

    def __getitem__(self, i):
        return [p for p in self._points if p is not None][i]

    def __contains__(self, point) -> bool:
        return self._count.get(point, 0) > 0

    def point(self, key) -> Params | None:
        """The point held under ``key`` (None if taken out or never put)."""
        slot = self._slot.get(key)
        return None if slot is None else self._points[slot]

    # ------------------------------------------------------------ changes

    def put(self, key, point: Params) -> None:
        """Hold ``point`` under ``key`` (a new key goes last; a known one keeps its place)."""
        slot = self._slot.get(key)
        if slot is None:
            slot = self._slot[key] = len(self._points)
            self._keys.append(key)
            self._points.append(None)
            self._stored.append(None)
            self._row.append(None)
        if self._points[slot] is not None:
            if self._points[slot] == point:
                return
            self.take(key)
        if self._stored[slot] != point:
            # A new row; the slot's old row, if any, stays absent for good.
            self._row[slot] = self._store_row(slot, point)
            self._stored[slot] = point
        self._points[slot] = point
        self._count[point] = self._count.get(point, 0) + 1
        self._present += 1
        n, row = self._row[slot]
        self._blocks[n][3][row] = True

    def take(self, key) -> None:
        """Take the point held under ``key`` out (its place is kept for a ``put``)."""
        slot = self._slot.get(key)
        if slot is None or self._points[slot] is None:
            return
        point = self._points[slot]
        self._points[slot] = None
        self._count[point] -= 1
        self._present -= 1
        n, row = self._row[slot]
        self._blocks[n][3][row] = False

    def _store_row(self, slot: int, point: Params) -> tuple[int, int]:
        n = point.n_channels
        v = self.space.vector(point)
        block = self._blocks.get(n)
        if block is None:
            block = self._blocks[n] = [np.empty((8, len(v))), np.empty(8, dtype=np.intp), 0,
                                       np.zeros(8, dtype=bool)]
        mat, slots, used, present = block
        if used == len(mat):
            block[0] = mat = np.concatenate([mat, np.empty_like(mat)])
            block[1] = slots = np.concatenate([slots, np.empty_like(slots)])
            block[3] = np.concatenate([present, np.zeros(len(present), dtype=bool)])
        mat[used] = v
        slots[used] = slot
        block[2] = used + 1
        return n, used

    def _rows(self, n: int):
        """(matrix, slots) of the present points with ``n`` channels."""
        block = self._blocks.get(n)
        if block is None:
            return None, None
        mat, slots, used, present = block
        keep = np.flatnonzero(present[:used])
        return mat[keep], slots[keep]

    # ----------------------------------------------------------- geometry

    def _squared(self, point: Params):
        """(slots, squared distances as x * x sums) to the present points of ``point``'s
        channel count, summed parameter by parameter in the scalar method's order."""
        mat, slots = self._rows(point.n_channels)
        if mat is None or not len(slots):
            return None, None
        diff = mat - np.asarray(self.space.vector(point))
        sq = diff * diff
        acc = sq[:, 0].copy()
        for j in range(1, sq.shape[1]):
            acc += sq[:, j]
        return slots, acc

    def within(self, point: Params, radius: float) -> list[tuple[float, object]]:
        """(distance, key) of every present point of ``point``'s channel count within
        ``radius`` of it (``point`` itself too, if present), in the order added."""
        mat, slots = self._rows(point.n_channels)
        if mat is None or not len(slots):
            return []
        v = self.space.vector(point)
        diff = mat - np.asarray(v)
        sq = diff * diff
        acc = sq[:, 0].copy()
        for j in range(1, sq.shape[1]):
            acc += sq[:, j]
        hit = np.sqrt(acc) <= radius * (1 + _MARGIN)
        out = []
        # Each hit's distance the scalar way (ParameterSpace.distance: its row holds the
        # vector of its point, the same floats), in the order added.
        for s, row in sorted(zip(slots[hit].tolist(), mat[hit].tolist())):
            dist = math.sqrt(sum([(x - y) ** 2 for x, y in zip(v, row)]))
            if dist <= radius:
                out.append((dist, self._keys[s]))
        return out

    def unexplored(self, point: Params, radius: float) -> bool:
        """``ParameterSpace.unexplored(point, self, radius)``."""
        slots, sq = self._squared(point)
        if slots is None:
            return True
        d = np.sqrt(sq)
        if bool((d < radius * (1 - _MARGIN)).any()):
            return False
        near = slots[d <= radius * (1 + _MARGIN)]
        return all(self.space.distance(point, self._points[s]) > radius for s in near)

    def in_direction(self, origin: Params, t: Transform, *, reach: float = 1.5,
                     cone: float = 0.9) -> list[Params]:
        """``ParameterSpace.in_direction(origin, t, self, ...)``, in the order added.

        Exact: the scalar method's steps, lengths and cosines use products only, which
        the matrix reproduces bit for bit when summed in the same order."""
        tv = self.space._tvector(t)
        tlen = math.sqrt(sum(v * v for v in tv))
        if tlen == 0:
            return []
        mat, slots = self._rows(origin.n_channels)
        if mat is None or not len(slots):
            return []
        step = mat - np.asarray(self.space.vector(origin))
        sq = step * step
        prod = step * np.asarray(tv)
        s2, dot = sq[:, 0].copy(), prod[:, 0].copy()
        for j in range(1, sq.shape[1]):
            s2 += sq[:, j]
            dot += prod[:, j]
        slen = np.sqrt(s2)
        ok = (slen != 0) & ~(slen > reach * tlen)
        with np.errstate(divide="ignore", invalid="ignore"):
            cos = dot / (slen * tlen)
        ok &= cos >= cone
        hits = sorted(int(s) for s in slots[ok])
        return [p for p in (self._points[s] for s in hits) if p != origin]
