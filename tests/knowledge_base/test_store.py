"""The store refuses what it cannot safely use, and keeps what it is given."""

from __future__ import annotations

import sqlite3

import pytest

from knowledge_base.store import Store, StoreError


def _filled(path):
    s = Store.open(path)
    run = s.new_run(seed=1, algorithm="test", config={"budget": 10})
    s.add_candidate(run, 1, "1.0-2.0-5.0", 1, "seed")
    for seq in range(1, 200):
        s.add_result(run, seq=seq, cid=1, image=f"img{seq}", stage=0, quality=0.5,
                     seconds=0.01, components={"q": 0.5}, diagnostics={}, failure=None)
    s.close()
    return path


def test_round_trip_of_runs_candidates_results(tmp_path):
    path = _filled(tmp_path / "a.db")
    with Store.open(path, create=False) as s:
        assert [r.run for r in s.runs()] == [1]
        assert s.candidates(1)[0].text == "1.0-2.0-5.0"
        assert s.count_results(1) == 199
        assert s.results(1)[0].components == {"q": 0.5}


def test_plain_sqlite_file_is_not_a_teacher_store(tmp_path):
    path = tmp_path / "other.db"
    conn = sqlite3.connect(path)
    conn.execute("CREATE TABLE t (x)")
    conn.commit()
    conn.close()
    with pytest.raises(StoreError, match="not a TEACHER store"):
        Store.open(path)


def test_newer_schema_is_refused(tmp_path):
    path = _filled(tmp_path / "new.db")
    conn = sqlite3.connect(path)
    conn.execute("UPDATE meta SET value='99' WHERE key='schema'")
    conn.commit()
    conn.close()
    with pytest.raises(StoreError, match="newer"):
        Store.open(path)


def test_truncated_store_is_refused(tmp_path):
    path = _filled(tmp_path / "cut.db")
    conn = sqlite3.connect(path)
    conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    conn.close()
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    for extra in ("-wal", "-shm"):
        (tmp_path / f"cut.db{extra}").unlink(missing_ok=True)
    with pytest.raises(StoreError, match="truncated|damaged"):
        Store.open(path)


def test_a_second_live_run_is_refused(tmp_path):
    path = _filled(tmp_path / "busy.db")
    first = Store.open(path)
    first.lock()
    second = Store.open(path)
    with pytest.raises(StoreError, match="locked by a live run"):
        second.lock()
    first.close()
    second.lock()  # free again once the first run is gone
    second.close()


def test_missing_directory_is_a_usage_error(tmp_path):
    from knowledge_base.errors import UsageError

    with pytest.raises(UsageError, match="does not exist"):
        Store.open(tmp_path / "nope" / "x.db")


def test_json_text_is_json_dumps_and_survives_a_refused_value():
    import json

    from knowledge_base import store

    value = {"b": [1, 2.5, None], "a": {"x": float("nan"), "y": "é"}, "c": (1, 2)}
    want = json.dumps(value, sort_keys=True, default=store._jsonable)
    loop: dict = {}
    loop["self"] = loop
    with pytest.raises(ValueError, match="Circular"):
        store._json(loop)
    del loop["self"]
    assert store._json(loop) == "{}"        # the shared encoder forgot the failed one
    assert store._json(value) == want
