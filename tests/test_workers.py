"""fcsitl.workers.PriorityPool: the ready task of the highest priority starts first; results and
exceptions come back as from a ProcessPoolExecutor; one worker means inline, in order."""

import os

import pytest

from fcsitl.workers import PriorityPool


def _record(path, tag):
    with open(path, "a") as f:
        f.write(f"{tag}\n")
    return tag, os.getpid()


def _fail(msg):
    raise ValueError(msg)


def test_ready_tasks_start_by_priority_then_submission(tmp_path):
    log = tmp_path / "order.txt"
    # one worker process: the queue decides the order (submitted before any wait: none started yet)
    with PriorityPool(2) as pool:
        pool.workers = 1  # a single task in flight at a time, still in a worker process
        futs = [
            pool.submit(0.5, _record, log, "plot-a"),
            pool.submit(3.0, _record, log, "job-hinf"),
            pool.submit(100.0, _record, log, "job-mu"),
            pool.submit(0.5, _record, log, "plot-b"),
            pool.submit(3.0, _record, log, "job-lsdp"),
        ]
        done = pool.wait(futs, every=True)
    assert done == set(futs)
    assert log.read_text().split() == ["job-mu", "job-hinf", "job-lsdp", "plot-a", "plot-b"]
    assert all(f.result()[1] != os.getpid() for f in futs)  # ran in a worker, not here


def test_results_and_exceptions_come_back(tmp_path):
    with PriorityPool(2) as pool:
        ok = pool.submit(1.0, _record, tmp_path / "x", "a")
        bad = pool.submit(2.0, _fail, "boom")
        assert pool.wait([ok, bad], every=True) == {ok, bad}
    assert ok.result()[0] == "a"
    with pytest.raises(ValueError, match="boom"):
        bad.result()


def test_wait_returns_as_soon_as_one_is_done(tmp_path):
    with PriorityPool(2) as pool:
        futs = [pool.submit(1.0, _record, tmp_path / "y", str(i)) for i in range(4)]
        first = pool.wait(futs)
        assert first and first <= set(futs)
        assert pool.wait(futs, every=True) == set(futs)


def test_one_worker_runs_inline_in_submission_order(tmp_path):
    log = tmp_path / "inline.txt"
    with PriorityPool(1) as pool:
        a = pool.submit(0.1, _record, log, "first")
        b = pool.submit(9.0, _record, log, "second")
        bad = pool.submit(5.0, _fail, "inline boom")
        assert a.done() and b.done() and bad.done()  # at once, before any wait
        assert pool.wait([a, b], every=True) == {a, b}
    assert log.read_text().split() == ["first", "second"]
    assert a.result() == ("first", os.getpid())
    with pytest.raises(ValueError, match="inline boom"):
        bad.result()


def test_waiting_on_a_foreign_future_is_refused():
    import concurrent.futures as cf

    with PriorityPool(2) as pool, pytest.raises(RuntimeError, match="does not run"):
        pool.wait([cf.Future()])


def test_leaving_on_an_exception_cancels_the_queue(tmp_path):
    log = tmp_path / "cancel.txt"
    with pytest.raises(KeyError), PriorityPool(2) as pool:
        queued = [pool.submit(1.0, _record, log, str(i)) for i in range(5)]
        raise KeyError("leave before any wait")
    assert all(f.cancelled() for f in queued)
    assert not log.exists()
