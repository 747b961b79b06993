"""The algorithms TEACHER can tune: built-in spaces, and any user's callable.

Built in:

* ``stereo`` — the multi-channel edgel matcher (thesis 5.1).  Its space is
  table 5.1's channels (sigma-low-high per channel); with ``tune_matcher``
  the matcher's similarity thresholds and search window (tables 2.2 / 5.1,
  as the thesis's chapter 7 proposes) join as shared parameters, written
  after ``:`` (``2.4-2.0-5.0/1.0-2.0-5.0:gradient=10,orientation=30``).  A
  shared parameter left out takes its default, so every old string parses.
* ``sgbm`` — OpenCV's StereoSGBM on the same database and objective
  (engine/algorithms/sgbm.py).

A user's algorithm (``teacher tune --evaluator package.module:object``):
``object`` is either a full Evaluator (``space``, ``images()``,
``evaluate(params, image) -> Measurement``, knowledge_base/evaluator.py), or
anything with these attributes (a module, a class instance, a namespace):

    parameters   sequence of parameter descriptions, each a dict with name and
                 either low, high (a float; "integer": True for whole numbers;
                 "log": True to tune its order of magnitude, low > 0) or
                 "choices": [names] (categorical); optionally unit, default,
                 resolution, scale, doc -- or a knowledge_base.space.Parameter.
                 Ranges may be negative.
    images       sequence of image ids (strings), or a callable returning it
    evaluate     evaluate(params, image) -> value, where params is a dict
                 name -> value (int for integer parameters, the choice's name
                 for categorical ones, the value itself for log-scale ones)
                 and image one of the ids; it returns a number, or (value,
                 components) with components a dict of named numbers, or a
                 dict with a "quality" key (other keys become components; an
                 optional "diagnostics" dict is passed to the rules), or a
                 Measurement
    direction    optional: "maximize" or "minimize" the value (any sign); by
                 default the value is a quality >= 0 to maximise
    seeds        optional: dict name -> dict of values (or candidate string);
                 default one seed of every parameter's default (else midpoint)
    name         optional: the algorithm's name in reports

An exception raised by ``evaluate`` or a value that is not a finite number
(below 0 for a quality) is recorded as a failed subtest, never the end of the
run; a failed subtest counts as quality 0, or with a direction as the worst
value of the run so far.  A user's parameters form one channel, so Table
5.2's rules move all of them.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util
import inspect
import math
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

from knowledge_base.errors import UsageError
from knowledge_base.evaluator import Measurement
from knowledge_base.space import Parameter, ParameterSpace, Params, SpaceError
from stereo import match_pair
from stereo import parameters as stereo_parameters

ALGORITHMS = ("stereo", "sgbm")
# Also accepted by --algorithm: sleep:TIME[:SPREAD%], tests that only sleep (engine/algorithms/sleeping.py).
SLEEP = "sleep:"


# The matcher's similarity thresholds and initial search window (tables 2.2 and
# 5.1).  Defaults are read from stereo.match_pair's signature, so a candidate
# without a suffix is exactly the matcher the channels-only space tunes.  The
# window is a share of each scene's search range, not pixels: one database
# mixes scenes of 14 and 75 px disparity, and a tile's left margin is its
# scene's range, so a window wider than the range finds nothing more.
_MATCH_DEFAULTS = {k: v.default for k, v in inspect.signature(match_pair).parameters.items()}


def _matcher_parameters() -> tuple[Parameter, ...]:
    d = _MATCH_DEFAULTS
    out = [
        Parameter("gradient", 1.0, 50.0, unit="intensity/px", resolution=0.5,
                  default=float(d["gradient"]), scale=2.5,
                  doc="largest difference of gradient magnitudes of a match"),
        Parameter("orientation", 1.0, 30.0, unit="degrees", resolution=0.5,
                  default=float(d["orientation"]), scale=2.0,
                  doc="largest difference of gradient directions of a match"),
    ]
    if "intensity" in d:
        out.append(Parameter("intensity", 1.0, 50.0, unit="intensity", resolution=0.5,
                             default=float(d["intensity"]), scale=2.5,
                             doc="largest difference of the intensities beside a match"))
    out += [
        Parameter("vertical", 0.0, 3.0, unit="px", integer=True, default=float(d["vertical"]),
                  scale=1.0, doc="vertical position tolerance (0 = same row only)"),
        Parameter("window", 0.2, 1.0, unit="x scene search range", resolution=0.05,
                  default=1.0, scale=0.1,
                  doc="initial search window as a share of the scene's search range"),
    ]
    return tuple(out)


MATCHER_PARAMETERS: tuple[Parameter, ...] = _matcher_parameters()


def stereo_space(tune_matcher: bool = False,
                 matcher: Mapping[str, float] | None = None) -> ParameterSpace:
    """Table 5.1's space for the multi-channel edgel matcher, with table 6.1's seeds.

    With ``tune_matcher`` the similarity thresholds and search window are shared
    parameters too; ``matcher`` (fixed match_pair options of the run) moves
    their defaults.
    """
    shared: tuple[Parameter, ...] = ()
    if tune_matcher:
        fixed = dict(matcher or {})
        shared = tuple(
            dataclasses.replace(p, default=float(fixed[p.name])) if p.name in fixed else p
            for p in MATCHER_PARAMETERS
        )
    return ParameterSpace(
        name="edgel-stereo" + ("+matcher" if tune_matcher else ""),
        channel=tuple(Parameter(**d) for d in stereo_parameters.CHANNEL_PARAMETERS),
        min_channels=stereo_parameters.MIN_CHANNELS,
        max_channels=stereo_parameters.MAX_CHANNELS,
        shared=shared,
        ordered=(("low", "high"),),
        named=dict(stereo_parameters.SEEDS),
        doc="multi-channel edgel stereo matcher (thesis 5.1)",
    )


# ------------------------------------------------------------ user algorithms

def _parameter(desc, where: str) -> tuple[Parameter, float | None]:
    """A Parameter (without default: the text always spells every value) and its default."""
    if isinstance(desc, Parameter):
        p = desc
    elif isinstance(desc, Mapping):
        d = dict(desc)
        name = d.pop("name", None)
        if name is None:
            raise UsageError(f"{where}: a parameter description lacks 'name'")
        try:
            if "choices" in d:
                d.pop("low", None), d.pop("high", None), d.pop("integer", None)
                p = Parameter.categorical(name, d.pop("choices"), **d)
            else:
                try:
                    low, high = float(d.pop("low")), float(d.pop("high"))
                except KeyError as exc:
                    raise UsageError(f"{where}: parameter {name!r} lacks {exc.args[0]!r} "
                                     "(give low and high, or choices)") from None
                if d.pop("log", False):
                    p = Parameter.log_scale(name, low, high, **d)
                else:
                    if "resolution" not in d and not d.get("integer"):
                        d["resolution"] = 10.0 ** math.floor(math.log10((high - low) / 1000)) \
                            if high > low else 0.1
                    p = Parameter(name=name, low=low, high=high, **d)
        except TypeError as exc:
            raise UsageError(f"{where}: parameter {name!r}: {exc}") from None
    else:
        raise UsageError(f"{where}: parameter description {desc!r} is not a dict or Parameter")
    default = p.default
    return dataclasses.replace(p, default=None), default


DIRECTIONS = ("quality", "maximize", "minimize")


def direction_of(target, where: str = "") -> str:
    """quality (a value >= 0 to maximise, the default), maximize or minimize."""
    d = str(getattr(target, "direction", None) or "quality").strip().lower()
    d = {"maximise": "maximize", "minimise": "minimize", "max": "maximize",
         "min": "minimize"}.get(d, d)
    if d not in DIRECTIONS:
        raise UsageError(f"{where}: direction {d!r}: give maximize or minimize")
    return d


def user_space(parameters, *, name: str = "user", seeds=None, where: str = "") -> ParameterSpace:
    """The space of a user's parameter list: one channel holding every parameter."""
    if not parameters:
        raise UsageError(f"{where}: the algorithm describes no parameters")
    pairs = [_parameter(d, where) for d in parameters]
    params = tuple(p for p, _ in pairs)
    space = ParameterSpace(name=name, channel=params, min_channels=1, max_channels=1,
                           doc=f"user algorithm {name}")

    def text(values: Mapping[str, float]) -> str:
        missing = [p.name for p in params if p.name not in values]
        if missing:
            raise UsageError(f"{where}: seed {dict(values)} lacks {', '.join(missing)}")
        return space.format(Params((tuple(p.to_internal(values[p.name]) for p in params),)))

    named: dict[str, str] = {}
    if seeds:
        for key, value in dict(seeds).items():
            named[str(key)] = value if isinstance(value, str) else text(value)
    else:
        # Defaults are held as the space holds values (decades, choice indices).
        named["default"] = space.format(Params((tuple(
            d if d is not None else p.quantise((p.low + p.high) / 2) for p, d in pairs),)))
    space = dataclasses.replace(space, named=named)
    for key, value in named.items():
        try:
            space.parse(value)
        except SpaceError as exc:
            raise UsageError(f"{where}: seed {key}: {exc}") from None
    return space


def _as_measurement(out, seconds: float, direction: str = "quality") -> Measurement:
    """A user's return value as a Measurement (see the module docstring)."""
    if isinstance(out, Measurement):
        return out
    components: dict = {}
    diagnostics: dict = {}
    if isinstance(out, Mapping):
        if "quality" not in out:
            return Measurement.failed(f"evaluate returned a dict without 'quality': "
                                      f"{sorted(out)}", seconds)
        rest = dict(out)
        quality = rest.pop("quality")
        diagnostics = dict(rest.pop("diagnostics", None) or {})
        components = rest
    elif isinstance(out, tuple) and len(out) == 2:
        quality, components = out[0], dict(out[1] or {})
    else:
        quality = out
    try:
        quality = float(quality)
        components = {str(k): float(v) for k, v in components.items()}
        diagnostics = {str(k): float(v) for k, v in diagnostics.items()}
    except (TypeError, ValueError) as exc:
        return Measurement.failed(f"evaluate returned a non-number: {exc}", seconds)
    if direction == "minimize":
        # The engine maximises; a cost is its negative (the report turns it back).
        components.setdefault("cost", quality)
        quality = -quality
    return Measurement(quality=quality, components=components, seconds=seconds,
                       diagnostics=diagnostics).checked(signed=direction != "quality")


class CallableEvaluator:
    """A user's ``evaluate(params, image)`` behind the Evaluator protocol.

    Built from a spec (``package.module:object`` or ``path/file.py:object``),
    it pickles as the spec and imports it again in the worker, so the user's
    object need not pickle; built from an object, it pickles the object.
    """

    def __init__(self, target, *, spec: str | None = None) -> None:
        where = spec or repr(target)
        self.spec = spec
        self._target = target
        self.name = str(getattr(target, "name", None) or (spec or "user").rsplit(":", 1)[-1])
        for attr in ("parameters", "images", "evaluate"):
            if not hasattr(target, attr):
                raise UsageError(f"evaluator {where} has no attribute {attr!r}; see "
                                 "docs/rules.md 'Tune your own algorithm'")
        if not callable(target.evaluate):
            raise UsageError(f"evaluator {where}: 'evaluate' is not callable")
        self.space = user_space(target.parameters, name=self.name,
                                seeds=getattr(target, "seeds", None), where=where)
        self.direction = direction_of(target, where)
        self._images = [str(i) for i in (target.images() if callable(target.images)
                                          else target.images)]

    def images(self) -> Sequence[str]:
        return list(self._images)

    def values(self, params: Params) -> dict:
        """The user's view of a point: name -> value (int for integer parameters, the
        choice for categorical ones, the value itself for log-scale ones)."""
        return self.space.by_name(params)

    def evaluate(self, params: Params, image: str) -> Measurement:
        import time

        t0 = time.perf_counter()
        try:
            values = self.values(params)
            out = self._target.evaluate(values, image)
        except Exception as exc:  # noqa: BLE001 - the user's algorithm may raise anything
            text = f"{type(exc).__name__}: {exc}".splitlines()[0]
            return Measurement.failed(f"{image}: {text}", time.perf_counter() - t0)
        return _as_measurement(out, time.perf_counter() - t0, self.direction)

    def __getstate__(self):
        state = dict(self.__dict__)
        if self.spec is not None:
            state["_target"] = None
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        if self._target is None:
            self._target = load_object(self.spec)

    def __repr__(self) -> str:
        return f"CallableEvaluator({self.spec or self.name}, {len(self._images)} images)"


def load_object(spec: str):
    """The object ``spec`` names: ``package.module:attr.attr`` or ``path/file.py:attr``.

    Without ``:attr`` the module itself is the object.  UsageError (one line)
    for a module that does not import or a missing attribute.
    """
    module_part, _, attr = spec.partition(":")
    if not module_part:
        raise UsageError(f"--evaluator {spec!r}: write package.module:object")
    try:
        if module_part.endswith(".py"):
            path = Path(module_part).resolve()
            if not path.is_file():
                raise UsageError(f"--evaluator {spec!r}: no file {path}")
            name = f"teacher_user_{path.stem}"
            module = sys.modules.get(name)
            if module is None or getattr(module, "__file__", None) != str(path):
                loader_spec = importlib.util.spec_from_file_location(name, path)
                module = importlib.util.module_from_spec(loader_spec)
                sys.modules[name] = module
                loader_spec.loader.exec_module(module)
        else:
            # `teacher tune --evaluator mymod:obj` run from the folder that holds
            # mymod.py finds it, as `python -c 'import mymod'` would there.
            here = os.getcwd()
            if here not in sys.path and "" not in sys.path:
                sys.path.insert(0, here)
            module = importlib.import_module(module_part)
    except UsageError:
        raise
    except Exception as exc:  # noqa: BLE001 - whatever the user's module raises on import
        raise UsageError(f"--evaluator {spec!r}: cannot import {module_part}: "
                         f"{type(exc).__name__}: {exc}".splitlines()[0]) from None
    obj = module
    for part in filter(None, attr.split(".")):
        if not hasattr(obj, part):
            raise UsageError(f"--evaluator {spec!r}: {module_part} has no attribute {part!r}")
        obj = getattr(obj, part)
    return obj


def load_evaluator(spec: str):
    """The Evaluator ``spec`` names: a full Evaluator as it is, or a user's callable adapted."""
    obj = load_object(spec)
    if isinstance(obj, type):
        try:
            obj = obj()
        except Exception as exc:  # noqa: BLE001 - the user's constructor
            raise UsageError(f"--evaluator {spec!r}: {obj.__name__}() failed: {exc}") from None
    if isinstance(getattr(obj, "space", None), ParameterSpace) and callable(
            getattr(obj, "evaluate", None)) and callable(getattr(obj, "images", None)):
        return obj
    return CallableEvaluator(obj, spec=spec)
