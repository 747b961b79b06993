"""The persistent store: one SQLite file that is the user's knowledge base.

It holds runs (configuration, seed, status), candidates (parameters, origin,
parent), every test result (candidate, image, quality and its components,
time, diagnostics, failure) and every rule firing that shaped a candidate's
fate (rule, activating facts, bindings, note).  A result is committed before
working memory sees it, so a crash loses nothing that was measured.

Records read back are plain frozen dataclasses; the store knows no engine,
no screen and no particular algorithm.
"""

from __future__ import annotations

import json
import math
import os
import sqlite3
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from threading import get_ident

from knowledge_base.errors import TeacherError, UsageError

SCHEMA_VERSION = 1
APPLICATION_ID = 0x54454348  # "TECH": marks a TEACHER store

# Tests stopped before they measured anything (at a duration deadline) are kept
# apart from results, so no statistic, report or replay counts them.
_CANCELLED_TABLE = """
CREATE TABLE IF NOT EXISTS cancelled (
    run INTEGER NOT NULL REFERENCES runs(run),
    seq INTEGER NOT NULL,             -- the test's number in the run (never also in results)
    cid INTEGER NOT NULL,
    image TEXT NOT NULL,
    stage INTEGER NOT NULL,
    seconds REAL NOT NULL,            -- wall seconds it ran before it was stopped
    reason TEXT NOT NULL,
    PRIMARY KEY (run, seq)
);
"""

# What reports read of a run's decisions, as data (kind, candidate, stage, reason);
# the firings' notes are sentences for people.  Kinds: dropped (a candidate
# leaves the pool; at a stage cut in rank order), chosen (a test of the candidate
# was decided; reason: its guidance), proposed (a generating rule's proposal became
# the candidate; reason: the rule's because), selected (the run's answer).
_EVENTS_TABLE = """
CREATE TABLE IF NOT EXISTS events (
    run INTEGER NOT NULL REFERENCES runs(run),
    seq INTEGER NOT NULL,             -- event number in the run, from 1
    fire INTEGER NOT NULL,            -- the firing that made it (0: none)
    tests INTEGER NOT NULL,           -- tests issued when it happened
    rule TEXT NOT NULL,
    kind TEXT NOT NULL,
    cid INTEGER NOT NULL,             -- 0: no candidate
    stage INTEGER NOT NULL,
    reason TEXT NOT NULL,
    PRIMARY KEY (run, seq)
);
"""

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS runs (
    run INTEGER PRIMARY KEY,
    started REAL NOT NULL,
    finished REAL,
    status TEXT NOT NULL,             -- running | finished | failed | interrupted
    seed INTEGER NOT NULL,
    algorithm TEXT NOT NULL,
    config TEXT NOT NULL,             -- JSON
    selected INTEGER,                 -- cid
    summary TEXT                      -- JSON, written at the end
);
CREATE TABLE IF NOT EXISTS candidates (
    run INTEGER NOT NULL REFERENCES runs(run),
    cid INTEGER NOT NULL,
    text TEXT NOT NULL,
    channels INTEGER NOT NULL,
    origin TEXT NOT NULL,             -- 'seed', 'seed:<name>', 'from:<run>:<cid>' or a rule name
    parent INTEGER NOT NULL DEFAULT 0,
    episode INTEGER NOT NULL DEFAULT 0,
    created_seq INTEGER NOT NULL DEFAULT 0,
    PRIMARY KEY (run, cid)
);
CREATE TABLE IF NOT EXISTS results (
    id INTEGER PRIMARY KEY,
    run INTEGER NOT NULL REFERENCES runs(run),
    seq INTEGER NOT NULL,             -- the test's number in the run, from 1
    cid INTEGER NOT NULL,
    image TEXT NOT NULL,
    stage INTEGER NOT NULL,
    quality REAL NOT NULL,
    seconds REAL NOT NULL,
    components TEXT NOT NULL,         -- JSON
    diagnostics TEXT NOT NULL,        -- JSON
    failure TEXT,
    UNIQUE (run, seq)
);
CREATE INDEX IF NOT EXISTS results_by_candidate ON results(run, cid);
CREATE TABLE IF NOT EXISTS firings (
    id INTEGER PRIMARY KEY,
    run INTEGER NOT NULL REFERENCES runs(run),
    fire INTEGER NOT NULL,            -- firing number in the run
    tests INTEGER NOT NULL,           -- tests issued when it fired
    rule TEXT NOT NULL,
    cids TEXT NOT NULL,               -- ',1,5,' : candidates it concerns
    episode INTEGER NOT NULL DEFAULT 0,
    facts TEXT NOT NULL,              -- JSON: activating facts
    bindings TEXT NOT NULL,           -- JSON
    note TEXT NOT NULL DEFAULT ''
);
CREATE UNIQUE INDEX IF NOT EXISTS firings_by_run_fire ON firings(run, fire);
CREATE TABLE IF NOT EXISTS stages (
    run INTEGER NOT NULL REFERENCES runs(run),
    idx INTEGER NOT NULL,
    name TEXT NOT NULL,
    guidance TEXT NOT NULL,
    tests INTEGER NOT NULL,
    n INTEGER NOT NULL,
    started_at INTEGER NOT NULL,      -- tests issued when it began
    PRIMARY KEY (run, idx)
);
""" + _CANCELLED_TABLE + _EVENTS_TABLE


class StoreError(TeacherError):
    """The store file cannot be used as it is."""


class StoreWriteError(StoreError):
    """A write to the store failed mid-run (disk full, read-only, file gone).

    Everything committed before it is kept; the run is left resumable.
    """


# Fault injection for the storage tests: the store may grow to this many pages
# (SQLite's own limit, PRAGMA max_page_count), so a full disk can be simulated
# where no small file system can be mounted.
_MAX_PAGES = os.environ.get("TEACHER_STORE_MAX_PAGES")

# Locks held by this process: (device, inode) -> descriptor.  A descriptor is
# never closed while the process lives: closing any descriptor of a file drops
# every POSIX lock the process holds on it, SQLite's own included.
_LOCK_FDS: dict[tuple[int, int], int] = {}
_HELD: set[tuple[int, int]] = set()


def _identity(path: Path) -> tuple[int, int] | None:
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_dev, st.st_ino


def _lock_holder(key: tuple[int, int]) -> str:
    """Which process holds the flock on the file ``key`` (Linux: /proc/locks)."""
    if key in _HELD:
        return f"pid {os.getpid()}, this process"
    try:
        with open("/proc/locks") as fh:
            lines = fh.read().splitlines()
    except OSError:
        return "another process"
    for line in lines:
        parts = line.split()
        if len(parts) < 6 or parts[1] != "FLOCK" or parts[4] == "->":
            continue
        dev, _, ino = parts[5].rpartition(":")
        if ino.isdigit() and int(ino) == key[1]:
            major, _, minor = dev.partition(":")
            try:
                if os.makedev(int(major, 16), int(minor, 16)) != key[0]:
                    continue
            except ValueError:
                continue
            return f"pid {parts[4]}"
    return "another process"


def _write_failure(exc: BaseException) -> str:
    text = str(exc).lower()
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror.lower()
    if "full" in text:
        return "the disk is full"
    if "readonly" in text or "read-only" in text:
        return "the store became read-only"
    if "i/o" in text:
        return "a disk I/O error"
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__


def _reads(method):
    """A read of a damaged store is one StoreError naming it, never a traceback."""
    import functools

    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        try:
            return method(self, *args, **kwargs)
        except (sqlite3.DatabaseError, ValueError, TypeError, UnicodeDecodeError) as exc:
            raise self._damaged(exc) from None
    return wrapper


@dataclass(frozen=True)
class RunRecord:
    run: int
    started: float
    finished: float | None
    status: str
    seed: int
    algorithm: str
    config: dict
    selected: int | None
    summary: dict | None


@dataclass(frozen=True)
class CandidateRecord:
    run: int
    cid: int
    text: str
    channels: int
    origin: str
    parent: int
    episode: int
    created_seq: int


@dataclass(frozen=True)
class ResultRecord:
    run: int
    seq: int
    cid: int
    image: str
    stage: int
    quality: float
    seconds: float
    components: dict
    diagnostics: dict
    failure: str | None


@dataclass(frozen=True)
class CancelledRecord:
    run: int
    seq: int
    cid: int
    image: str
    stage: int
    seconds: float
    reason: str


@dataclass(frozen=True)
class FiringRecord:
    run: int
    fire: int
    tests: int
    rule: str
    cids: tuple[int, ...]
    episode: int
    facts: list
    bindings: dict
    note: str


@dataclass(frozen=True)
class EventRecord:
    run: int
    seq: int
    fire: int
    tests: int
    rule: str
    kind: str
    cid: int
    stage: int
    reason: str


def _json(value) -> str:
    # json.dumps(value, sort_keys=True, default=_jsonable): the C encoder json.dumps
    # uses, called directly (json.JSONEncoder.encode builds it anew at every call, in
    # Python), with the same arguments, so the text is the same.  One encoder serves
    # every call in the thread that loaded this module (the driver's): its markers (the
    # containers being encoded, for the circular check) are empty again after each
    # encoding, and emptied after one that raised.  Another thread makes its own.
    if _C_ENCODE is None:
        return _ENCODER.encode(value)
    if isinstance(value, str):
        return _ASCII(value)
    if get_ident() != _OWNER:
        return "".join(_C_ENCODER({}, _jsonable, _ASCII, None, ": ", ", ", True, False, True)(
            value, 0))
    try:
        return "".join(_C_ENCODE(value, 0))
    except BaseException:
        _MARKERS.clear()
        raise


def _json_list(items: list) -> str:
    """``_json(items)`` for a list of dicts, each item's JSON text kept on it where it
    has a place for it (a ``json`` slot: engine/inference/host.py's FactSummary), so
    a fact in many firing records is encoded once.  json.dumps writes a list as its
    items' texts joined by ", " in brackets, so the text is the same."""
    parts = []
    for item in items:
        text = getattr(item, "json", None)
        if text is None:
            if not isinstance(item, dict):
                return _json(items)
            text = _json(item)
            try:
                item.json = text
            except AttributeError:
                pass
        parts.append(text)
    return "[" + ", ".join(parts) + "]"


def _jsonable(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if hasattr(value, "items"):
        return dict(value.items())
    if isinstance(value, (set, frozenset, tuple)):
        return list(value)
    return repr(value)


_ENCODER = json.JSONEncoder(sort_keys=True, default=_jsonable)
_C_ENCODER = json.encoder.c_make_encoder
_ASCII = json.encoder.encode_basestring_ascii
_MARKERS: dict = {}
_OWNER = get_ident()
_C_ENCODE = (None if _C_ENCODER is None else
             _C_ENCODER(_MARKERS, _jsonable, _ASCII, None, ": ", ", ", True, False, True))

_INSERT_FIRING = ("INSERT INTO firings (run, fire, tests, rule, cids, episode, facts, bindings, "
                  "note) VALUES (?,?,?,?,?,?,?,?,?)")
_INSERT_EVENT = "INSERT OR REPLACE INTO events VALUES (?,?,?,?,?,?,?,?,?)"


class Store:
    """One TEACHER store file.

    Open with :meth:`open`; every write method commits before returning, except
    :meth:`add_firings`, whose rows ride along with the next commit.
    """

    def __init__(self, path: Path, conn: sqlite3.Connection):
        self.path = path
        self.conn = conn
        self._pending_firings: list[tuple] = []
        self._lock_key: tuple[int, int] | None = None
        self._identity = _identity(path)
        # The live run of this store (for the message of a failed write).
        self.live_run: int | None = None
        # Set once a write failed: later writes are not tried, nothing is lost twice.
        self.broken: StoreWriteError | None = None
        self._keep_connection = False
        self._pending_events: list[tuple] = []

    # ------------------------------------------------------------- opening

    @classmethod
    def open(cls, path: str | os.PathLike, *, create: bool = True) -> Store:
        p = Path(path)
        if p.is_dir():
            raise UsageError(f"store {p} is a directory; give a file path such as {p}/teacher.db")
        if not p.parent.exists():
            raise UsageError(f"store {p}: directory {p.parent} does not exist; create it first")
        exists = p.exists() and p.stat().st_size > 0
        if not exists and not create:
            raise UsageError(f"store {p} does not exist; run `teacher tune --store {p}` first")
        if exists:
            cls._check_header(p)
        elif not os.access(p.parent, os.W_OK):
            raise UsageError(f"store {p}: directory {p.parent} is not writable; choose another --store")
        wal_missing = exists and not Path(f"{p}-wal").exists()
        try:
            conn = sqlite3.connect(str(p), timeout=5.0, isolation_level=None)
            conn.execute("PRAGMA journal_mode=WAL")
            conn.execute("PRAGMA synchronous=NORMAL")
            conn.execute("PRAGMA foreign_keys=ON")
        except sqlite3.OperationalError as exc:
            raise UsageError(f"store {p} cannot be opened ({exc}); check the path and permissions") from None
        except sqlite3.DatabaseError as exc:
            raise StoreError(f"store {p} is not a TEACHER store or is damaged ({exc})") from None
        store = cls(p, conn)
        store._wal_missing = wal_missing
        if exists:
            store._check_integrity()
        store._ensure_schema(exists)
        store._identity = _identity(p)
        if _MAX_PAGES:
            conn.execute(f"PRAGMA max_page_count={int(_MAX_PAGES)}")
        return store

    def _damaged(self, exc: BaseException) -> StoreError:
        what = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        return StoreError(
            f"store {self.path} is damaged ({what}); restore it from a backup, salvage it "
            f"with `sqlite3 {self.path} .recover`, or give another --store")

    def _check_integrity(self) -> None:
        """SQLite's own quick check, which reads the write-ahead log too."""
        try:
            rows = self.conn.execute("PRAGMA quick_check(3)").fetchall()
        except sqlite3.DatabaseError as exc:
            self.conn.close()
            raise self._damaged(exc) from None
        found = [line for r in rows for line in str(r[0]).splitlines()
                 if line.strip() and not line.startswith("*** in database")]
        if found != ["ok"]:
            self.conn.close()
            raise self._damaged(ValueError(found[0] if found else "quick_check failed"))

    @staticmethod
    def _check_header(p: Path) -> None:
        try:
            with open(p, "rb") as fh:
                head = fh.read(100)
        except OSError as exc:
            raise UsageError(f"store {p} cannot be read ({exc.strerror}); check permissions") from None
        if not head.startswith(b"SQLite format 3\x00"):
            raise StoreError(f"store {p} is not a TEACHER store (not an SQLite file); give another --store")
        if len(head) < 100:
            raise StoreError(f"store {p} is truncated; restore it from a backup or use a new --store")
        app_id = int.from_bytes(head[68:72], "big")
        if app_id not in (0, APPLICATION_ID):
            raise StoreError(f"store {p} is an SQLite file of another application; give another --store")

    def _ensure_schema(self, existed: bool) -> None:
        c = self.conn
        try:
            if existed:
                app_id = c.execute("PRAGMA application_id").fetchone()[0]
                tables = {r[0] for r in c.execute("SELECT name FROM sqlite_master WHERE type='table'")}
                if app_id == 0 and not tables and getattr(self, "_wal_missing", False):
                    raise StoreError(
                        f"store {self.path} holds no tables: its write-ahead log "
                        f"{self.path.name}-wal, where SQLite keeps the latest writes, is "
                        "missing; restore both files from a backup or give another --store"
                    )
                if app_id != APPLICATION_ID or "meta" not in tables:
                    raise StoreError(
                        f"store {self.path} is not a TEACHER store; give another --store"
                    )
                row = c.execute("SELECT value FROM meta WHERE key='schema'").fetchone()
                version = int(row[0]) if row else 0
                if version > SCHEMA_VERSION:
                    raise StoreError(
                        f"store {self.path} has schema {version}, newer than this TEACHER "
                        f"({SCHEMA_VERSION}); upgrade TEACHER"
                    )
                if version < SCHEMA_VERSION:
                    self._migrate(version)
                try:
                    c.execute(_CANCELLED_TABLE)
                    c.execute(_EVENTS_TABLE)
                except sqlite3.OperationalError:
                    pass  # a read-only store: readers find no cancelled tests
                try:
                    c.execute("CREATE UNIQUE INDEX IF NOT EXISTS firings_by_run_fire "
                              "ON firings(run, fire)")
                except sqlite3.OperationalError:
                    pass  # read-only; or an old store with fire numbers recorded twice
                except sqlite3.IntegrityError:
                    pass
            else:
                c.execute("BEGIN")
                for stmt in _SCHEMA.split(";"):
                    if stmt.strip():
                        c.execute(stmt)
                c.execute(f"PRAGMA application_id={APPLICATION_ID}")
                c.execute("INSERT OR REPLACE INTO meta VALUES ('schema', ?)", (str(SCHEMA_VERSION),))
                c.execute("INSERT OR REPLACE INTO meta VALUES ('created', ?)", (str(time.time()),))
                c.execute("COMMIT")
        except sqlite3.DatabaseError as exc:
            if not existed:
                # A store that could not even be created leaves nothing behind.
                try:
                    c.close()
                finally:
                    for extra in ("", "-wal", "-shm"):
                        Path(f"{self.path}{extra}").unlink(missing_ok=True)
                raise UsageError(f"store {self.path} cannot be created ({_write_failure(exc)});"
                                 " free some space or choose another --store") from None
            raise self._damaged(exc) from None

    def _migrate(self, version: int) -> None:
        """Bring an older schema up to date (none exist yet before version 1)."""
        raise StoreError(f"store {self.path} has unknown schema {version}; use a new --store")

    def close(self) -> None:
        import fcntl

        try:
            self.flush()
        finally:
            if not self._keep_connection:
                try:
                    self.conn.close()
                except sqlite3.Error:
                    pass
            if self._lock_key is not None:
                fd = _LOCK_FDS.get(self._lock_key)
                if fd is not None:
                    fcntl.flock(fd, fcntl.LOCK_UN)
                _HELD.discard(self._lock_key)
                self._lock_key = None

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -------------------------------------------------------------- writes

    def _tx(self, statements: Iterable[tuple[str, Sequence]]):
        if self.broken is not None:
            raise self.broken
        self._check_identity()
        c = self.conn
        cur = None
        # The buffered firings and events leave the buffer before the transaction, so an
        # interruption (SIGTERM raises in the driver at any bytecode) just after COMMIT
        # cannot leave them to be written twice; a rolled-back transaction puts them back.
        firings, self._pending_firings = self._pending_firings, []
        events, self._pending_events = self._pending_events, []
        try:
            try:
                # BEGIN inside the try: an interruption just after it still rolls back,
                # rather than leaving a transaction open for the next write to trip on.
                c.execute("BEGIN IMMEDIATE")
                for sql, args in statements:
                    cur = c.execute(sql, args)
                # The buffered rows in one statement each (rows and row ids as one insert
                # per row would give them).
                if firings:
                    c.executemany(_INSERT_FIRING, firings)
                if events:
                    c.executemany(_INSERT_EVENT, events)
                c.execute("COMMIT")
            except BaseException:
                if c.in_transaction:
                    try:
                        c.execute("ROLLBACK")
                    except sqlite3.Error:
                        pass
                    self._pending_firings[:0] = firings
                    self._pending_events[:0] = events
                raise
        except sqlite3.IntegrityError:
            raise
        except (sqlite3.OperationalError, sqlite3.DatabaseError) as exc:
            raise self._stop(_write_failure(exc)) from None
        return cur

    def _kept(self) -> str:
        run = self.live_run
        try:
            if run is None:
                return "everything committed"
            n = self.count_results(run)
            return f"its {n} committed result{'' if n == 1 else 's'}"
        except StoreError:
            return "everything committed"

    def _stop(self, what: str, *, saved: str | None = None,
              kept: str | None = None) -> StoreWriteError:
        """The one line a failed write ends the run with; later writes are not tried."""
        run = self.live_run
        where = saved or str(self.path)
        kept = kept or self._kept()
        resume = (f"`teacher tune --resume {run} --store {where}`" if run is not None
                  else f"`teacher tune --resume --store {where}`")
        self.broken = StoreWriteError(
            f"store {self.path}: {what}; run {run} stopped, {kept} kept in {where}; "
            f"resume with {resume} once it is fixed"
            if saved is None else
            f"store {self.path}: {what}; run {run} stopped, {kept} saved in {where}; "
            f"resume with {resume}"
        )
        self._pending_firings.clear()
        self._pending_events.clear()
        return self.broken

    def _check_identity(self) -> None:
        """Refuse to write into a store that was deleted or replaced under the run.

        The open connection still holds the old file, so what it held is saved:
        back at its path if the file is gone, beside it if another file took its place.
        """
        now = _identity(self.path)
        if now == self._identity or self._identity is None:
            return
        if now is None:
            target, what = self.path, "the file was deleted during the run"
        else:
            target = self.path.with_name(self.path.name + f".saved-{os.getpid()}")
            what = "the file was replaced by another during the run"
            # Closing the connection would delete the WAL of the file now at the path.
            self._keep_connection = True
        kept = self._kept()
        tmp = target.with_name(target.name + ".part")
        try:
            dest = sqlite3.connect(str(tmp))
            try:
                self.conn.backup(dest)
            finally:
                dest.close()
            if now is None:
                # The old file's log and index go with it: SQLite would replay a log
                # left at path-wal into the file saved at the path.
                self.conn.close()
                self._keep_connection = True
                for extra in ("-wal", "-shm"):
                    Path(f"{self.path}{extra}").unlink(missing_ok=True)
            os.replace(tmp, target)
        except (OSError, sqlite3.Error) as exc:
            raise self._stop(f"{what}, and saving what it held failed ({exc})",
                             kept=kept) from None
        raise self._stop(what, saved=str(target), kept=kept)

    def flush(self) -> None:
        if (self._pending_firings or self._pending_events) and self.broken is None:
            self._tx(())

    def new_run(self, *, seed: int, algorithm: str, config: dict) -> int:
        cur = self._tx([(
            "INSERT INTO runs (started, status, seed, algorithm, config) VALUES (?,?,?,?,?)",
            (time.time(), "running", seed, algorithm, _json(config)),
        )])
        self.live_run = int(cur.lastrowid)
        return self.live_run

    def add_candidate(self, run: int, cid: int, text: str, channels: int, origin: str,
                      parent: int = 0, episode: int = 0, created_seq: int = 0) -> None:
        self._tx([(
            "INSERT INTO candidates VALUES (?,?,?,?,?,?,?,?)",
            (run, cid, text, channels, origin, parent, episode, created_seq),
        )])

    def add_result(self, run: int, *, seq: int, cid: int, image: str, stage: int,
                   quality: float, seconds: float, components: dict, diagnostics: dict,
                   failure: str | None) -> None:
        self.add_results(run, [dict(seq=seq, cid=cid, image=image, stage=stage,
                                    quality=quality, seconds=seconds, components=components,
                                    diagnostics=diagnostics, failure=failure)])

    def add_results(self, run: int, rows: list[dict]) -> None:
        """Several results (each with ``add_result``'s fields) in one transaction."""
        self._tx([(
            "INSERT INTO results (run, seq, cid, image, stage, quality, seconds, components, "
            "diagnostics, failure) VALUES (?,?,?,?,?,?,?,?,?,?)",
            (run, r["seq"], r["cid"], r["image"], r["stage"], float(r["quality"]),
             float(r["seconds"]), _json(r["components"]), _json(r["diagnostics"]),
             r["failure"]),
        ) for r in rows])

    def add_cancelled(self, run: int, *, seq: int, cid: int, image: str, stage: int,
                      seconds: float, reason: str) -> None:
        """A test stopped before it measured anything; not a result."""
        self._tx([(
            "INSERT INTO cancelled VALUES (?,?,?,?,?,?,?)",
            (run, seq, cid, image, stage, float(seconds), reason),
        )])

    def add_firing(self, run: int, *, fire: int, tests: int, rule: str, cids: Iterable[int],
                   episode: int, facts: list, bindings: dict, note: str) -> None:
        ids = sorted({int(c) for c in cids if c})
        self._pending_firings.append((
            run, fire, tests, rule, "," + ",".join(map(str, ids)) + "," if ids else "",
            episode, _json_list(facts), _json(bindings), note,
        ))

    def add_event(self, run: int, *, seq: int, fire: int, tests: int, rule: str, kind: str,
                  cid: int = 0, stage: int = 0, reason: str = "") -> None:
        """Record one decision as data (written with the next firings)."""
        self._pending_events.append((run, seq, fire, tests, rule, kind, int(cid or 0),
                                     int(stage), reason))

    def events(self, run: int, kind: str | None = None) -> list[EventRecord]:
        """The run's events in order (of one ``kind`` if given)."""
        self.flush()
        sql = ("SELECT run, seq, fire, tests, rule, kind, cid, stage, reason FROM events "
               "WHERE run=?")
        args: list = [run]
        if kind is not None:
            sql += " AND kind=?"
            args.append(kind)
        try:
            rows = self.conn.execute(sql + " ORDER BY seq", args).fetchall()
        except sqlite3.OperationalError:
            return []  # a read-only store of before events: none recorded
        return [EventRecord(*r) for r in rows]

    def add_stage(self, run: int, idx: int, name: str, guidance: str, tests: int, n: int,
                  started_at: int) -> None:
        self._tx([(
            "INSERT OR REPLACE INTO stages VALUES (?,?,?,?,?,?,?)",
            (run, idx, name, guidance, tests, n, started_at),
        )])

    def reopen_run(self, run: int) -> None:
        """Make a run resumable: keep its results, forget what replay will redo.

        Candidates, stages and firings are regenerated identically when the run
        is replayed from its results (engine/run/resume.py).
        """
        self._pending_firings.clear()
        self.live_run = run
        self._pending_events.clear()
        self._tx([
            ("DELETE FROM firings WHERE run=?", (run,)),
            ("DELETE FROM events WHERE run=?", (run,)),
            ("DELETE FROM candidates WHERE run=?", (run,)),
            ("DELETE FROM stages WHERE run=?", (run,)),
            ("UPDATE runs SET status='running', finished=NULL, selected=NULL, summary=NULL "
             "WHERE run=?", (run,)),
        ])

    @_reads
    def unfinished_runs(self) -> list[RunRecord]:
        return [r for r in self.runs() if r.status != "finished"]

    def lock(self) -> None:
        """Hold the store for one live run; refuse if another live run holds it.

        The lock is on the file itself (its device and inode), not on its name, so a
        second writer is refused through a symbolic or hard link too; it leaves no
        file behind and dies with the process that holds it.
        """
        import fcntl

        key = _identity(self.path)
        if key is None:
            raise StoreError(f"store {self.path} disappeared; give another --store")
        fd = _LOCK_FDS.get(key)
        if fd is None:
            try:
                fd = os.open(self.path, os.O_RDONLY)
            except OSError as exc:
                raise UsageError(f"store {self.path} cannot be opened ({exc.strerror}); "
                                 "check its permissions") from None
            _LOCK_FDS[key] = fd
        try:
            if key in _HELD:
                raise BlockingIOError
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _lock_holder(key)
            raise StoreError(f"store {self.path} is locked by a live run ({holder}); wait for "
                             "it to finish or give another --store") from None
        _HELD.add(key)
        self._lock_key = key

    def finish_run(self, run: int, *, status: str, selected: int | None, summary: dict) -> None:
        if self.broken is not None:
            return  # the run stays resumable as it is; the failure is already said
        self._tx([(
            "UPDATE runs SET finished=?, status=?, selected=?, summary=? WHERE run=?",
            (time.time(), status, selected, _json(summary), run),
        )])

    # --------------------------------------------------------------- reads

    @_reads
    def runs(self) -> list[RunRecord]:
        rows = self.conn.execute("SELECT * FROM runs ORDER BY run").fetchall()
        return [self._run(r) for r in rows]

    @_reads
    def run(self, run: int) -> RunRecord:
        row = (self.conn.execute("SELECT * FROM runs WHERE run=?", (run,)).fetchone()
               if -2**63 <= run < 2**63 else None)
        if row is None:
            known = ", ".join(str(r.run) for r in self.runs()) or "none"
            raise UsageError(f"run {run} is not in store {self.path} (runs: {known}); see `teacher runs`")
        return self._run(row)

    @_reads
    def latest_run(self) -> RunRecord:
        runs = self.runs()
        if not runs:
            raise UsageError(f"store {self.path} holds no runs; run `teacher tune` first")
        return runs[-1]

    @staticmethod
    def _run(r) -> RunRecord:
        return RunRecord(r[0], r[1], r[2], r[3], r[4], r[5], json.loads(r[6]), r[7],
                         json.loads(r[8]) if r[8] else None)

    @_reads
    def candidates(self, run: int) -> list[CandidateRecord]:
        rows = self.conn.execute(
            "SELECT * FROM candidates WHERE run=? ORDER BY cid", (run,)
        ).fetchall()
        return [CandidateRecord(*r) for r in rows]

    @_reads
    def candidate(self, run: int, cid: int) -> CandidateRecord:
        row = self.conn.execute(
            "SELECT * FROM candidates WHERE run=? AND cid=?", (run, cid)
        ).fetchone() if -2**63 <= cid < 2**63 else None
        if row is None:
            raise UsageError(f"candidate C{cid} is not in run {run}; see `teacher show {run}`")
        return CandidateRecord(*row)

    @_reads
    def results(self, run: int, cid: int | None = None) -> list[ResultRecord]:
        if cid is None:
            rows = self.conn.execute(
                "SELECT run, seq, cid, image, stage, quality, seconds, components, diagnostics, "
                "failure FROM results WHERE run=? ORDER BY seq", (run,)
            ).fetchall()
        else:
            rows = self.conn.execute(
                "SELECT run, seq, cid, image, stage, quality, seconds, components, diagnostics, "
                "failure FROM results WHERE run=? AND cid=? ORDER BY seq", (run, cid)
            ).fetchall()
        return [ResultRecord(r[0], r[1], r[2], r[3], r[4], r[5], r[6], json.loads(r[7]),
                             json.loads(r[8]), r[9]) for r in rows]

    @_reads
    def cancelled(self, run: int) -> list[CancelledRecord]:
        try:
            rows = self.conn.execute(
                "SELECT * FROM cancelled WHERE run=? ORDER BY seq", (run,)
            ).fetchall()
        except sqlite3.OperationalError:
            return []
        return [CancelledRecord(*r) for r in rows]

    @_reads
    def qualities(self, run: int) -> dict[int, list[float]]:
        """Each candidate's recorded qualities, in test order (for replay)."""
        out: dict[int, list[float]] = {}
        for cid, q in self.conn.execute(
            "SELECT cid, quality FROM results WHERE run=? ORDER BY seq", (run,)
        ):
            out.setdefault(cid, []).append(q)
        return out

    @_reads
    def firings(self, run: int, *, cid: int | None = None, episode: int | None = None,
                rule_prefix: str | None = None) -> list[FiringRecord]:
        sql = ("SELECT run, fire, tests, rule, cids, episode, facts, bindings, note FROM firings "
               "WHERE run=?")
        args: list = [run]
        if cid is not None:
            sql += " AND cids LIKE ?"
            args.append(f"%,{cid},%")
        if episode is not None:
            sql += " AND episode=?"
            args.append(episode)
        if rule_prefix is not None:
            sql += " AND rule LIKE ?"
            args.append(rule_prefix + "%")
        sql += " ORDER BY fire"
        self.flush()
        rows = self.conn.execute(sql, args).fetchall()
        return [FiringRecord(r[0], r[1], r[2], r[3],
                             tuple(int(x) for x in r[4].strip(",").split(",") if x),
                             r[5], json.loads(r[6]), json.loads(r[7]), r[8]) for r in rows]

    @_reads
    def stages(self, run: int) -> list[tuple]:
        return self.conn.execute(
            "SELECT idx, name, guidance, tests, n, started_at FROM stages WHERE run=? ORDER BY idx",
            (run,),
        ).fetchall()

    @_reads
    def count_results(self, run: int) -> int:
        return self.conn.execute("SELECT COUNT(*) FROM results WHERE run=?", (run,)).fetchone()[0]
