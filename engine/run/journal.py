"""The run's journal: the only writer of a live run to the store.

A run writes what it decides and measures as it goes: the run itself (opened,
reopened for resume, finished), its candidates, stages, results, stopped tests,
firings and events.  Every such write goes through one :class:`Journal`; the
Tuner (engine/run/tuning.py) makes it and hands it to the host as a service
(knowledge_base.host.Services.journal), and the host writes the firings, events,
candidates and stages its acts make.  Rules never write to the store.

Reads of a run (reports, resume's recorded results, ``--from RUN``) go to the
store directly; they change nothing.
"""

from __future__ import annotations

from collections.abc import Iterable

from knowledge_base.store import Store


class Journal:
    """Writes one live run (``run``) to ``store``."""

    def __init__(self, store: Store, run: int):
        self.store = store
        self.run = run

    @classmethod
    def new_run(cls, store: Store, *, seed: int, algorithm: str, config: dict) -> Journal:
        """Open a new run in the store and journal it."""
        return cls(store, store.new_run(seed=seed, algorithm=algorithm, config=config))

    @classmethod
    def reopen(cls, store: Store, run: int) -> Journal:
        """Journal ``run`` again for resume: its results stay; what replay redoes goes."""
        store.reopen_run(run)
        return cls(store, run)

    # ----------------------------------------------------- what the host writes

    def candidate(self, cid: int, text: str, channels: int, origin: str, parent: int,
                  episode: int, created_seq: int) -> None:
        self.store.add_candidate(self.run, cid, text, channels, origin, parent, episode,
                                 created_seq)

    def stage(self, index: int, name: str, guidance: str, tests: int, n: int,
              started_at: int) -> None:
        self.store.add_stage(self.run, index, name, guidance, tests, n, started_at)

    def firing(self, *, fire: int, tests: int, rule: str, cids: Iterable[int], episode: int,
               facts: list, bindings: dict, note: str) -> None:
        self.store.add_firing(self.run, fire=fire, tests=tests, rule=rule, cids=cids,
                              episode=episode, facts=facts, bindings=bindings, note=note)

    def event(self, *, seq: int, fire: int, tests: int, rule: str, kind: str, cid: int,
              stage: int, reason: str) -> None:
        self.store.add_event(self.run, seq=seq, fire=fire, tests=tests, rule=rule, kind=kind,
                             cid=cid, stage=stage, reason=reason)

    # ------------------------------------------------------ what the run writes

    def results(self, rows: list[dict]) -> None:
        """A burst of finished tests (each a dict of Store.add_result's fields), committed
        in one transaction before working memory sees any of them."""
        self.store.add_results(self.run, rows)

    def cancelled(self, *, seq: int, cid: int, image: str, stage: int, seconds: float,
                  reason: str) -> None:
        """A test stopped before it measured anything (not a result)."""
        self.store.add_cancelled(self.run, seq=seq, cid=cid, image=image, stage=stage,
                                 seconds=seconds, reason=reason)

    def flush(self) -> None:
        self.store.flush()

    def finish(self, *, status: str, selected: int | None, summary: dict) -> None:
        self.store.finish_run(self.run, status=status, selected=selected, summary=summary)
