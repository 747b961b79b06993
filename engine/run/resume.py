"""Resuming a run that was killed: working memory rebuilt by replaying the store.

The store holds every result a run committed, in the order the engine folded
them (results are handed back in test order, one fold before the next
decision).  Given the same seed, configuration and results, the rules make
exactly the same decisions, draw the same random numbers and fire in the same
order (the agenda's order is total).  So a run is resumed by starting it again
from the beginning with a runner that answers every test already in the store
from the store — no evaluation, no second record — and hands the tests that
were still in flight at the crash, and everything after, to the real runner.
Candidates, stages, firings and the random state come back exactly as they
were, and the run then goes on as if nothing had happened.
"""

from __future__ import annotations

from dataclasses import dataclass

from engine.runners.executors import Finished
from knowledge_base.evaluator import Measurement
from knowledge_base.space import Params
from knowledge_base.store import ResultRecord


@dataclass(frozen=True)
class RecordedFinished(Finished):
    """A test answered from the store: already committed, never recorded twice."""

    recorded: bool = True


class ReplayRunner:
    """Answers recorded tests from the store; passes the others to ``live``."""

    def __init__(self, recorded: list[ResultRecord], live):
        self.live = live
        self.width = live.width
        self._recorded = {
            r.seq: RecordedFinished(
                r.cid, r.image, r.seq,
                Measurement(quality=r.quality, components=r.components, seconds=r.seconds,
                            diagnostics=r.diagnostics, failure=r.failure),
                r.seconds,
            )
            for r in recorded
        }
        self._ready: list[Finished] = []
        self._live_seqs: set[int] = set()
        self.replayed = 0

    @property
    def busy(self) -> float:
        return float(getattr(self.live, "busy", 0.0))

    def submit(self, *, cid: int, params: Params, image: str, seq: int) -> None:
        rec = self._recorded.pop(seq, None)
        if rec is not None:
            if (rec.cid, rec.image) != (cid, image):
                from knowledge_base.errors import TeacherError

                raise TeacherError(
                    f"replay diverged at test {seq}: the store has C{rec.cid} on {rec.image}, "
                    f"the rules now ask for C{cid} on {image}; the rule files or the database "
                    "changed since the run started — resume with the same ones"
                )
            self._ready.append(rec)
            self.replayed += 1
            return
        self._live_seqs.add(seq)
        self.live.submit(cid=cid, params=params, image=image, seq=seq)

    def pending(self) -> int:
        return len(self._ready) + self.live.pending()

    def completed(self, *, wait: bool, timeout: float | None = None) -> list[Finished]:
        if self._ready:
            first_live = min(self._live_seqs, default=None)
            self._ready.sort(key=lambda f: f.seq)
            out = [f for f in self._ready if first_live is None or f.seq < first_live]
            if out:
                self._ready = self._ready[len(out):]
                return out
        got = self.live.completed(wait=wait, timeout=timeout)
        for f in got:
            self._live_seqs.discard(f.seq)
        return got

    def cancel(self, reason: str):
        return self.live.cancel(reason)

    def close(self) -> None:
        self.live.close()
