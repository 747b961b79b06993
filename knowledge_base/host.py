"""What a rule may read and call on ``self``: the one contract between rules and host.

A rule action runs as a method of the engine (engine/inference/host.py,
``TeacherEngine``), so ``self`` is the host.  Rules use only the members of
:class:`RuleHost` below; tests/knowledge_base/test_host.py checks every
``self.<name>`` in rules/*.py against this list.  ``LEGACY`` names the host
internals some rules still touch; each is to go (issue 15), none may be added.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, fields
from typing import Any, Protocol


def _silent(kind: str, data: dict) -> None:
    """An observer that ignores every event."""


@dataclass
class Services:
    """What a run hands the host, as one object injected once (``TeacherEngine.use``).

    The run (engine/run/tuning.py) and the rule tests (tests/rules/working_memory.py)
    build one; each field becomes the host attribute of the same name that rules read
    (RuleHost above).  ``store``, ``run_id`` and ``next_stage`` are LEGACY below.
    """

    space: Any
    rng: Any = None
    images: Sequence[str] = ()
    tests: Any = None
    scores: Any = None
    guidance_for: Callable | None = None
    goodness: Callable | None = None
    clock: Callable | None = None
    on_event: Callable[[str, dict], None] = _silent
    store: Any = None
    run_id: int = 0
    next_stage: Callable | None = None

    def install(self, host) -> None:
        """Set every service on ``host`` (the engine's ``use``)."""
        for f in fields(self):
            setattr(host, f.name, getattr(self, f.name))


class RuleHost(Protocol):
    """The host as a rule sees it."""

    # -- services (injected by the run, engine/run/tuning.py)
    space: Any                 # the ParameterSpace: parse, format, neighbours, transforms
    rng: Any                   # numpy Generator, seeded by the run
    images: Sequence[str]      # the run's test images, in the run's order
    tests: Any                 # the runner: submit(...) one test (rules/evaluation.py)
    scores: Any                # the blocked score model (engine/statistics/blocked.py)
    guidance_for: Callable     # strategy name -> Guidance (engine/statistics/guidance.py)
    goodness: Callable         # the selection's goodness of a candidate
    on_event: Callable         # (kind, data) -> None: tells the observer (live view)
    tests_issued: int          # tests issued so far (read only)

    # -- working memory
    def assert_fact(self, fact) -> Any: """Declare a fact; refuses a duplicate."""
    def change(self, fact, **values) -> Any: """Modify a fact; returns the new one."""
    def retract(self, fact) -> None: """Remove a fact."""
    def one_fact(self, cls) -> Any: """The single fact of ``cls`` (None if none)."""
    def all_facts(self, cls) -> Iterator: """Every fact of ``cls``."""
    def candidate(self, cid: int) -> Any: """The Candidate fact ``cid``."""
    def candidates(self, *, alive: bool | None = None) -> list: """Candidate facts."""
    def known_points(self) -> Sequence: """Every point in the pool: a PointSet (space.py)."""
    def pool_statistics(self, pool) -> tuple: """Mean and spread of the pool's means."""

    # -- acts
    def add_candidate(self, params, *, origin: str, parent: int = 0,
                      episode: int = 0) -> int: """A new candidate in the pool."""
    def retire(self, cand, reason: str) -> None: """A candidate leaves the pool."""
    def image_for(self, cand) -> str: """The next image ``cand`` has not seen."""
    def sync_deadline(self, deadline=None, **values) -> Any: """Update the Deadline."""
    def note(self, text: str, *, cids=(), episode: int = 0,
             event: str = "") -> None: """A sentence for people about this firing."""
    def event(self, kind: str, cid: int = 0, *, stage: int | None = None,
              reason: str = "") -> None: """A decision as data, for reports."""
    def halt(self) -> None: """Stop the engine (the run is over)."""


MEMBERS = frozenset(n for n in (*RuleHost.__annotations__, *vars(RuleHost))
                    if not n.startswith("_"))

# Host internals rules still use; to be replaced by members above (issue 15).
LEGACY = frozenset({
    "current",           # the firing under way (rules/generation.py, scheduling.py)
    "store", "run_id",   # rules/scheduling.py writes stages: the run's journal should
    "next_stage",        # the Tuner's planner, called from a rule (a call loop)
    "next_episode",      # a host counter moved by rules/scheduling.py
    "last_diagnostics",  # diagnostics beside working memory (rules/evaluation.py)
    "__dict__",          # hidden state of rules/domain.py
})
# Host attributes rules still assign (rules/scheduling.py moves these counters).
LEGACY_WRITES = frozenset({"tests_issued", "next_episode"})
