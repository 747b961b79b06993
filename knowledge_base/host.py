"""What a rule may read and call on ``self``: the one contract between rules and host.

A rule action runs as a method of the engine (engine/inference/host.py,
``TeacherEngine``), so ``self`` is the host.  Rules use only the members of
:class:`RuleHost` below; tests/knowledge_base/test_host.py checks every
``self.<name>`` in rules/*.py against this list, and that rules assign no
attribute of the host: what a rule keeps between firings is a fact, or lives
in the :class:`Ledger` below, never in hidden attributes of the host.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, fields
from typing import Any, Protocol


def _silent(kind: str, data: dict) -> None:
    """An observer that ignores every event."""


@dataclass
class Services:
    """What a run hands the host, as one object injected once (``TeacherEngine.use``).

    The run (engine/run/tuning.py) and the rule tests (tests/rules/working_memory.py)
    build one; each field becomes the host attribute of the same name (RuleHost
    below names those rules read).  ``journal`` (engine/run/journal.py: the only
    writer of the live run to the store; None records nothing) and ``clock`` are
    the host's own: rules never reach them.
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
    journal: Any = None
    plan_stage: Callable | None = None

    def install(self, host) -> None:
        """Set every service on ``host`` (the engine's ``use``)."""
        for f in fields(self):
            setattr(host, f.name, getattr(self, f.name))


@dataclass
class Ledger:
    """What rules remember between firings that is not a fact (``self.ledger``).

    One per engine, kept by the host.  Each field is written by the rules named
    beside it and read by those it names; nothing else touches it.  (Kept out
    of working memory on purpose: no rule pattern matches on these, and facts
    for them would renumber every later fact of the trace.)
    """

    # generating group -> the episode it last had a turn in (rules/turns.py)
    last_turn: dict[str, int] = field(default_factory=dict)
    # episode -> the Change its proposal in flight applies (rules/generation.py's
    # rules 6 and 7 write it, admit_proposal moves it to ``made_by``)
    proposed: dict[int, Any] = field(default_factory=dict)
    # cid -> the Change that made it from its parent (rules/well_tested.py's
    # record_transform reads it instead of re-deriving the step)
    made_by: dict[int, Any] = field(default_factory=dict)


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
    plan_stage: Callable       # (index, alive pool, tests issued) -> (the planned stage
    #                            after stage index, a sentence of what was planned or "");
    #                            engine/run/planner.py, it reads only what it is given
    on_event: Callable         # (kind, data) -> None: tells the observer (live view)
    tests_issued: int          # tests issued so far (read only; issue_test counts them)
    rule_files: dict           # rule name -> the file it was loaded from (read only)
    ledger: Ledger             # what rules remember that is not a fact (above)

    # -- working memory
    def assert_fact(self, fact) -> Any: """Declare a fact; refuses a duplicate."""
    def change(self, fact, **values) -> Any: """Modify a fact; returns the new one."""
    def retract(self, fact) -> None: """Remove a fact."""
    def facts_where(self, cls, field: str, value) -> list:
        """Every fact of ``cls`` whose ``field`` equals ``value`` (indexed)."""
    def one_fact(self, cls) -> Any: """The single fact of ``cls`` (None if none)."""
    def all_facts(self, cls) -> Iterator: """Every fact of ``cls``."""
    def candidate(self, cid: int) -> Any: """The Candidate fact ``cid``."""
    def candidates(self, *, alive: bool | None = None) -> list: """Candidate facts."""
    def known_points(self) -> Sequence: """Every point in the pool: a PointSet (space.py)."""
    def pool_statistics(self, pool) -> tuple:
        """(scores, residual variances) of ``pool``'s candidates from the run's blocked
        model now: the one score of a candidate (quality on the average image)."""
    def alive_arrays(self) -> tuple: """(cid, n, mean, var) arrays of the alive candidates."""

    # -- acts
    def add_candidate(self, params, *, origin: str, parent: int = 0,
                      episode: int = 0) -> int: """A new candidate in the pool."""
    def retire(self, cand, reason: str) -> None: """A candidate leaves the pool."""
    def image_for(self, cand) -> str: """The next image ``cand`` has not seen."""
    def open_stage(self, index: int, plan, *, start_pool: int) -> Any:
        """Stage ``index`` begins as ``plan`` says (name, guidance, tests, n, last): asserts
        its Stage fact, opened at the tests issued so far; the run's journal records it."""
    def issue_test(self, cid: int, image: str, *, reason: str) -> Any:
        """Decide a test: number it (``tests_issued`` + 1), tie it to this firing and
        assert its Action(kind="test", seq=that number); returns the Action."""
    def new_episode(self) -> int: """A fresh generation episode number: 1, 2, ..."""
    def sync_deadline(self, deadline=None, **values) -> Any: """Update the Deadline."""
    def note(self, text: str, *, cids=(), episode: int = 0,
             event: str = "") -> None: """A sentence for people about this firing."""
    def note_once(self, key, text: str, *, cids=(), episode: int = 0) -> bool:
        """``note`` the first time ``key`` is given; later calls say nothing (False)."""
    def mark(self, *, cids=(), episode: int = 0) -> None:
        """Tie this firing to candidates and an episode (``teacher why``), no sentence."""
    def event(self, kind: str, cid: int = 0, *, stage: int | None = None,
              reason: str = "") -> None:
        """A decision as data, for reports: ``dropped``, ``chosen``, ``proposed``,
        ``selected`` (knowledge_base/store.py's events table)."""
    def halt(self) -> None: """Stop the engine (the run is over)."""


MEMBERS = frozenset(n for n in (*RuleHost.__annotations__, *vars(RuleHost))
                    if not n.startswith("_"))
