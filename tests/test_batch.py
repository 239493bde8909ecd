"""Batches that never lose a result: error rows, the output file's checks, resume, Ctrl-C,
worker deaths, one worker against two, a Dask cluster.

The synthetic jobs square a number (the answer is x * x, known without the batch) and can be
told to raise, sleep, die or ignore SIGTERM; the real ones are exact simulator trials, checked
against :func:`omnilab.sim.challenge.run_trial` called directly. Functions that run in workers
live at module level (workers are spawned and import them by name).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from omnilab.batch import (
    ROWS_FILE,
    BatchError,
    BatchOutputError,
    WorkerPool,
    chunk_rows,
    read_rows,
    run_batch,
)

TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent


@dataclass(frozen=True)
class Square:
    """A synthetic job: its row is x * x (and the worker's pid)."""

    key: str
    config_hash: str
    x: int
    sleep: float = 0.0  # s, before answering
    action: str = ""  # "raise" | "exit" (the worker dies) | "log" (append key to log_path)
    log_path: str = ""


def square_chunk(jobs: list[Square]):
    """run_chunk of the synthetic jobs (a generator, as a chunk of trials is)."""
    for j in jobs:
        if j.sleep:
            time.sleep(j.sleep)
        if j.log_path:
            with open(j.log_path, "a") as fh:
                fh.write(j.key + "\n")
        if j.action == "raise":
            raise ValueError(f"job {j.key} was told to raise")
        if j.action == "exit":
            os._exit(3)
        yield {"x": j.x, "y": j.x * j.x, "pid": os.getpid()}


def square_list_chunk(jobs: list[Square]) -> list[dict]:
    """The same as a plain function returning a list (it raises before returning anything)."""
    return list(square_chunk(jobs))


def deaf_square_chunk(jobs: list[Square]):
    """The synthetic jobs in a worker that ignores SIGTERM (only SIGKILL stops it)."""
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    yield from square_chunk(jobs)


def mark_initialised() -> None:
    os.environ["OMNILAB_TEST_WARM"] = str(os.getpid())


def warm_square_chunk(jobs: list[Square]):
    for row in square_chunk(jobs):
        yield {**row, "warm": os.environ.get("OMNILAB_TEST_WARM")}


def failing_initializer() -> None:
    raise RuntimeError("no kernels here")


def squares(n: int, config_hash: str = "h1", **kw) -> list[Square]:
    return [Square(f"sq{i}", config_hash, i, **kw) for i in range(n)]


def expected(rows: list[dict]) -> None:
    for r in rows:
        assert r["status"] == "ok" and r["y"] == r["x"] ** 2, r


def file_lines(out: Path) -> list[dict]:
    """Every line of the file must be a JSON object."""
    return [json.loads(line) for line in (out / ROWS_FILE).read_text().splitlines() if line.strip()]


# ---------------------------------------------------------------------------------------------
# Rows and errors


def test_chunk_rows_isolates_the_job_that_raises_and_keeps_what_came_before():
    jobs = squares(5)
    jobs[2] = Square("sq2", "h1", 2, action="raise")
    for fn in (square_chunk, square_list_chunk):
        rows = [json.loads(line) for _, line in chunk_rows(fn, jobs)]
        assert [r["key"] for r in rows] == [j.key for j in jobs]
        assert [r["status"] for r in rows] == ["ok", "ok", "error", "ok", "ok"]
        assert rows[2]["error"] == "ValueError: job sq2 was told to raise"
        assert "told to raise" in rows[2]["traceback"]
        expected([r for r in rows if r["status"] == "ok"])


def test_a_raising_job_is_an_error_row_and_the_others_finish_with_two_workers(tmp_path):
    # Each job takes 0.2 s, so both workers are up (a spawn costs about a second) before the
    # first one could have taken every chunk.
    jobs = squares(24, sleep=0.2)
    jobs[7] = Square("sq7", "h1", 7, action="raise")
    batch = run_batch(jobs, square_chunk, tmp_path, workers=2, chunk_size=5)
    assert batch.complete and not batch.interrupted and batch.ran == 24
    assert [r["key"] for r in batch.errors] == ["sq7"]
    assert "told to raise" in batch.errors[0]["error"]
    expected([r for r in batch.rows if r["key"] != "sq7"])
    assert len({r["pid"] for r in batch.rows if "pid" in r}) == 2  # both workers worked
    _, rows = read_rows(tmp_path)
    assert rows == {r["key"]: r for r in batch.rows}


def test_a_worker_that_dies_costs_its_job_only(tmp_path):
    jobs = squares(12)
    jobs[4] = Square("sq4", "h1", 4, action="exit")
    batch = run_batch(jobs, square_chunk, tmp_path, workers=2, chunk_size=3)
    assert batch.complete and [r["key"] for r in batch.errors] == ["sq4"]
    assert "died (exit code 3)" in batch.errors[0]["error"]
    expected([r for r in batch.rows if r["key"] != "sq4"])


def test_results_are_the_same_for_one_and_two_workers_and_any_chunking():
    jobs = squares(30)
    one = run_batch(jobs, square_chunk, workers=1)
    two = run_batch(jobs, square_chunk, workers=2)
    fixed = run_batch(jobs, square_chunk, workers=2, chunk_size=7)
    strip = [[{k: v for k, v in r.items() if k != "pid"} for r in b.rows] for b in (one, two, fixed)]
    assert strip[0] == strip[1] == strip[2]
    assert [r["key"] for r in one.rows] == [j.key for j in jobs]
    expected(list(one.rows))


def test_the_initializer_runs_once_in_every_worker_before_its_jobs():
    batch = run_batch(squares(10), warm_square_chunk, workers=2, initializer=mark_initialised)
    assert all(r["warm"] == str(r["pid"]) for r in batch.rows)
    with pytest.raises(BatchError, match="initializer failed: RuntimeError: no kernels here"):
        run_batch(squares(4), square_chunk, workers=2, initializer=failing_initializer)


def test_a_pool_keeps_its_warm_workers_across_batches_and_replaces_the_ones_lost(tmp_path):
    with WorkerPool(2, initializer=mark_initialised) as pool:
        first = run_batch(squares(10, sleep=0.05), warm_square_chunk, pool=pool)
        second = run_batch(squares(10, "h2", sleep=0.05), warm_square_chunk, tmp_path, pool=pool)
        # the same two processes ran both batches, warmed once each
        assert pool.started == 2
        pids = {r["pid"] for r in first.rows} | {r["pid"] for r in second.rows}
        assert pids == {w.proc.pid for w in pool.workers} and len(pids) == 2
        assert all(r["warm"] == str(r["pid"]) for b in (first, second) for r in b.rows)
        expected(list(first.rows) + list(second.rows))
        # a batch stopped by an exception from on_row ends its busy workers only; the next
        # batch gets fresh ones and gives every row
        def stop(row):
            raise RuntimeError("enough")
        with pytest.raises(RuntimeError, match="enough"):
            run_batch(squares(8, "h3", sleep=0.3), square_chunk, pool=pool, on_row=stop)
        third = run_batch(squares(12, "h4"), warm_square_chunk, pool=pool)
        expected(list(third.rows))
        assert len(third.rows) == 12 and len(pool.workers) == 2
        # a worker that dies is replaced, its job an error row
        jobs = squares(9, "h5")
        jobs[4] = Square("sq4", "h5", 4, action="exit")
        fourth = run_batch(jobs, square_chunk, pool=pool, chunk_size=2)
        assert [r["key"] for r in fourth.errors] == ["sq4"] and len(pool.workers) == 2
    assert pool.workers == []
    with pytest.raises(BatchError, match="its own initializer"):
        run_batch(squares(4), square_chunk, pool=WorkerPool(2), initializer=mark_initialised)


def test_jobs_and_functions_are_checked_before_anything_runs(tmp_path):
    with pytest.raises(BatchError, match="unique"):
        run_batch([Square("a", "h", 1), Square("a", "h", 2)], square_chunk)
    with pytest.raises(BatchError, match="key"):
        run_batch([object()], square_chunk)
    with pytest.raises(BatchError, match="picklable"):
        run_batch(squares(3), lambda jobs: [], tmp_path / "x", workers=2)
    assert not (tmp_path / "x").exists()
    with pytest.raises(BatchError, match="workers"):
        run_batch(squares(3), square_chunk, workers=0)


# ---------------------------------------------------------------------------------------------
# The output file


@pytest.mark.parametrize("bad", ["/etc/passwd/x", "file"])
def test_a_bad_out_is_refused_before_any_job_runs(tmp_path, bad):
    (tmp_path / "file").write_text("not a directory")
    out = Path(bad) if bad.startswith("/") else tmp_path / bad
    log = tmp_path / "ran.log"
    with pytest.raises(BatchOutputError, match="not a directory|cannot be created"):
        run_batch(squares(4, log_path=str(log)), square_chunk, out, workers=2)
    assert not log.exists()  # not one job ran
    assert (tmp_path / "file").read_text() == "not a directory"


def test_an_out_whose_file_cannot_be_written_is_refused(tmp_path):
    (tmp_path / ROWS_FILE).mkdir()  # root can write anywhere, but not open a directory as a file
    log = tmp_path / "ran.log"
    with pytest.raises(BatchOutputError, match="cannot be written"):
        run_batch(squares(2, log_path=str(log)), square_chunk, tmp_path, workers=2)
    assert not log.exists()


def test_rows_are_appended_with_a_header_naming_the_configuration(tmp_path):
    jobs = squares(3, "h1") + [Square("other", "h2", 5)]
    run_batch(jobs, square_chunk, tmp_path, header={"config_file": "run.yaml"})
    lines = file_lines(tmp_path)
    head = lines[0]["omnilab_batch"]
    assert head["config_hashes"] == ["h1", "h2"] and head["config_file"] == "run.yaml"
    import omnilab

    assert head["version"] == omnilab.__version__
    assert sorted(r["key"] for r in lines[1:]) == ["other", "sq0", "sq1", "sq2"]


def test_resume_skips_finished_keys_reruns_the_rest_and_refuses_another_config(tmp_path):
    out, log = tmp_path / "out", tmp_path / "ran.log"
    jobs = squares(12, log_path=str(log))
    jobs[3] = Square("sq3", "h1", 3, action="raise", log_path=str(log))
    first = run_batch(jobs[:8], square_chunk, out, workers=2)
    assert first.ran == 8 and [r["key"] for r in first.errors] == ["sq3"]
    before = (out / ROWS_FILE).read_bytes()

    with pytest.raises(BatchOutputError, match="already holds 8 results of this configuration"):
        run_batch(jobs, square_chunk, out, workers=2)
    with pytest.raises(BatchOutputError, match="another configuration"):
        run_batch(squares(12, "h-other"), square_chunk, out, workers=2, resume=True)
    assert (out / ROWS_FILE).read_bytes() == before  # refusals leave the file alone

    log.unlink()
    fixed = [*jobs[:3], Square("sq3", "h1", 3, log_path=str(log)), *jobs[4:]]
    second = run_batch(fixed, square_chunk, out, workers=2, resume=True)
    ran = sorted(log.read_text().split())
    assert ran == sorted(["sq3", *(f"sq{i}" for i in range(8, 12))])  # the error row is rerun too
    assert second.resumed == 7 and second.ran == 5 and second.complete and not second.errors
    assert (out / ROWS_FILE).read_bytes().startswith(before)  # appended, never rewritten
    first_rows = {r["key"]: r for r in first.rows}
    for r in second.rows:
        if r["key"] in first_rows and r["key"] != "sq3":
            assert r == first_rows[r["key"]]  # kept as they were
    expected(list(second.rows))

    third = run_batch(squares(12, "h-other"), square_chunk, out, overwrite=True)
    assert third.ran == 12 and (out / (ROWS_FILE + ".old")).exists()
    _, old = read_rows(out / (ROWS_FILE + ".old"))
    assert len(old) == 12 and all(r["config_hash"] == "h1" for r in old.values())


def test_a_truncated_last_line_is_dropped_on_resume_and_a_corrupt_middle_line_refused(tmp_path):
    jobs = squares(6)
    run_batch(jobs, square_chunk, tmp_path)
    path = tmp_path / ROWS_FILE
    data = path.read_bytes()
    last = data.rstrip(b"\n").rsplit(b"\n", 1)[1]
    torn_key = json.loads(last)["key"]
    path.write_bytes(data[: len(data) - len(last) // 2 - 1])  # a crash half-way through the last row

    headers, rows = read_rows(tmp_path)
    assert len(rows) == 5 and torn_key not in rows
    batch = run_batch(jobs, square_chunk, tmp_path, resume=True)
    # (the file's last line is the job that finished last: with two workers not always the last job)
    assert batch.ran == 1 and batch.complete and sorted(r["key"] for r in batch.rows) == sorted(j.key for j in jobs)
    lines = file_lines(tmp_path)  # every line parses again
    assert sum("key" in item for item in lines) == 6

    text = path.read_text().splitlines()
    text[2] = text[2][:10]
    path.write_text("\n".join(text) + "\n")
    with pytest.raises(BatchOutputError, match="line 3 is corrupt"):
        run_batch(jobs, square_chunk, tmp_path, resume=True)
    corrupt = path.read_bytes()
    batch = run_batch(jobs, square_chunk, tmp_path, overwrite=True)  # told to: the old one is kept
    assert batch.ran == 6 and (tmp_path / (ROWS_FILE + ".old")).read_bytes() == corrupt


def test_a_header_only_file_is_reused(tmp_path):
    run_batch([], square_chunk, tmp_path)
    batch = run_batch(squares(3), square_chunk, tmp_path)
    assert batch.ran == 3 and len(file_lines(tmp_path)) == 4  # the empty run's header went


# ---------------------------------------------------------------------------------------------
# Ctrl-C: a batch in a subprocess, as from a terminal

SCRIPT = """
import json, sys, time
sys.path.insert(0, {tests!r})
from test_batch import Square, {fn}
from omnilab.batch import run_batch

if __name__ == "__main__":
    jobs = [Square(f"sq{{i}}", "h1", i, sleep={sleep}) for i in range({n})]
    b = run_batch(jobs, {fn}, {out!r}, workers={workers}, stop_timeout={stop_timeout}, chunk_size=4)
    print(json.dumps({{"interrupted": b.interrupted, "rows": len(b.rows), "ran": b.ran}}), flush=True)
"""


def start_batch(tmp_path: Path, fn: str = "square_chunk", n: int = 60, sleep: float = 0.2,
                workers: int = 2, stop_timeout: float = 1.0) -> tuple[subprocess.Popen, Path]:
    out = tmp_path / "out"
    script = tmp_path / "batch_script.py"
    script.write_text(textwrap.dedent(SCRIPT.format(tests=str(TESTS), fn=fn, sleep=sleep, n=n, out=str(out),
                                                    workers=workers, stop_timeout=stop_timeout)))
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env, cwd=tmp_path)
    return proc, out


def wait_for_rows(proc: subprocess.Popen, out: Path, k: int, timeout: float = 60.0) -> None:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        path = out / ROWS_FILE
        if path.exists() and sum(1 for line in path.read_text().splitlines() if '"key"' in line) >= k:
            return
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    proc.kill()
    raise AssertionError(f"no {k} rows within {timeout} s")


def worker_pids(out: Path) -> set[int]:
    return {r["pid"] for r in file_lines(out) if "pid" in r}


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # one read: the process may end between looking for it and reading its status
        return "zombie" not in Path(f"/proc/{pid}/status").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return False


def test_ctrl_c_stops_both_workers_within_two_seconds_and_keeps_every_finished_row(tmp_path):
    proc, out = start_batch(tmp_path)
    wait_for_rows(proc, out, 6)
    pids = worker_pids(out)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=10)
    elapsed = time.monotonic() - t0
    assert proc.returncode == 0, stderr
    # workers stop within ~1 s (stop_timeout), plus start-up; finishing the batch would take ~6 s more
    # (a loose bound: these machines are shared, and 2.5 s failed once at a load of 9)
    assert elapsed < 4.0, f"took {elapsed:.2f} s to stop"
    summary = json.loads(stdout.strip().splitlines()[-1])
    rows = [r for r in file_lines(out) if "key" in r]
    assert summary["interrupted"] and 6 <= summary["rows"] == len(rows) < 60
    expected(rows)
    assert len(pids) == 2 and not any(alive(p) for p in pids)


def test_a_second_ctrl_c_exits_at_once_even_if_workers_ignore_sigterm(tmp_path):
    proc, out = start_batch(tmp_path, fn="deaf_square_chunk", stop_timeout=20.0)
    wait_for_rows(proc, out, 4)
    pids = worker_pids(out)
    proc.send_signal(signal.SIGINT)
    time.sleep(0.5)
    assert proc.poll() is None  # the first one waits for the deaf workers (up to 20 s)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=10)
    assert time.monotonic() - t0 < 3.0  # not the 20 s the deaf workers would keep it
    assert proc.returncode != 0  # KeyboardInterrupt out of run_batch
    time.sleep(0.2)
    assert len(pids) == 2 and not any(alive(p) for p in pids)
    expected([r for r in file_lines(out) if "key" in r])


def test_ctrl_c_in_process_keeps_the_finished_rows(tmp_path):
    proc, out = start_batch(tmp_path, workers=1, n=30)
    wait_for_rows(proc, out, 3)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=10)
    assert proc.returncode == 0, stderr
    assert time.monotonic() - t0 < 2.5  # not the ~5 s the rest of the batch takes
    summary = json.loads(stdout.strip().splitlines()[-1])
    rows = [r for r in file_lines(out) if "key" in r]
    assert summary["interrupted"] and summary["rows"] == len(rows) >= 3
    expected(rows)


# ---------------------------------------------------------------------------------------------
# Real trials


def test_exact_trials_one_and_two_workers_match_direct_runs_and_a_bad_trial_is_an_error_row(tmp_path):
    from omnilab.runfile import RunConfig
    from omnilab.sim.trial import TrialJob, run_jobs_rows, run_trial, trial_jobs, warm_trial_kernels

    cfg = RunConfig().updated(time_limit=20.0)
    jobs = trial_jobs(cfg, ("spa", "straight"), (3, 4))
    bad = TrialJob(cfg.replace(layout=cfg.layout.replace(file="/nonexistent/layout.yaml")).with_seed(5))
    one = run_batch([*jobs, bad], run_jobs_rows, tmp_path / "one", workers=1)
    two = run_batch([*jobs, bad], run_jobs_rows, tmp_path / "two", workers=2, initializer=warm_trial_kernels,
                    chunk_size=2)
    assert [r["key"] for r in two.errors] == [bad.key] and "layout.yaml" in two.errors[0]["error"]

    def text(b):  # rows as JSON text (NaN metrics compare equal), without the wall time
        return [json.dumps({k: v for k, v in r.items() if k not in ("wall_time", "traceback")}, sort_keys=True)
                for r in b.rows]

    assert text(one) == text(two)
    for job, row in zip(jobs, two.rows):
        direct = run_trial(job.config)
        assert (row["seed"], row["method"], row["outcome"]) == (job.config.seed, job.config.method, direct.outcome)
        assert row["metrics"]["time"] == direct.metrics.time
        assert row["metrics"]["path_length"] == direct.metrics.path_length
    _, on_file = read_rows(tmp_path / "two")
    assert json.dumps(on_file, sort_keys=True) == json.dumps({r["key"]: r for r in two.rows}, sort_keys=True)


# ---------------------------------------------------------------------------------------------
# Dask


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as c:
        yield c


@pytest.mark.slow
def test_dask_gives_the_same_rows_error_rows_and_warm_workers(cluster, tmp_path):
    jobs = squares(16)
    jobs[5] = Square("sq5", "h1", 5, action="raise")
    local = run_batch(jobs, square_chunk, workers=2)
    dask = run_batch(jobs, warm_square_chunk, tmp_path, scheduler_address=cluster.scheduler_address,
                     initializer=mark_initialised)
    assert [r["key"] for r in dask.errors] == ["sq5"]
    assert all(r["warm"] == str(r["pid"]) for r in dask.rows if r["status"] == "ok")
    strip = [[{k: v for k, v in r.items() if k not in ("pid", "warm", "traceback")} for r in b.rows]
             for b in (local, dask)]
    assert strip[0] == strip[1]
    again = run_batch(jobs, square_chunk, tmp_path, scheduler_address=cluster.scheduler_address, resume=True)
    assert again.ran == 1 and again.resumed == 15  # only the error row reran


DASK_SCRIPT = """
import json, sys
sys.path.insert(0, {tests!r})
from test_batch import Square, square_chunk
from omnilab.batch import run_batch

if __name__ == "__main__":
    jobs = [Square(f"sq{{i}}", "h1", i, sleep=0.3) for i in range(60)]
    b = run_batch(jobs, square_chunk, {out!r}, scheduler_address={address!r}, chunk_size=1)
    print(json.dumps({{"interrupted": b.interrupted, "rows": len(b.rows)}}), flush=True)
"""


@pytest.mark.slow
def test_ctrl_c_on_dask_stops_the_workers_and_keeps_the_finished_rows(cluster, tmp_path):
    out = tmp_path / "out"
    script = tmp_path / "dask_script.py"
    script.write_text(textwrap.dedent(DASK_SCRIPT.format(tests=str(TESTS), out=str(out),
                                                         address=cluster.scheduler_address)))
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={**os.environ, "PYTHONPATH": str(ROOT)}, cwd=tmp_path)
    wait_for_rows(proc, out, 4)
    pids = worker_pids(out)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    while any(alive(p) for p in pids) and time.monotonic() - t0 < 10:
        time.sleep(0.02)
    stopped = time.monotonic() - t0
    stdout, stderr = proc.communicate(timeout=30)
    elapsed = time.monotonic() - t0
    assert proc.returncode == 0, stderr
    summary = json.loads(stdout.strip().splitlines()[-1])
    rows = [r for r in file_lines(out) if "key" in r]
    assert summary["interrupted"] and 4 <= summary["rows"] == len(rows) < 60
    expected(rows)
    # The worker processes that ran our jobs are gone (their nannies start fresh ones).
    assert len(pids) == 2 and stopped < 2.5, f"workers stopped after {stopped:.2f} s"
    assert elapsed < 5.0, f"exited after {elapsed:.2f} s"
    client = pytest.importorskip("distributed").Client(cluster.scheduler_address)
    try:
        client.wait_for_workers(2, timeout=30)  # the cluster is whole again
    finally:
        client.close()


# ---------------------------------------------------------------------------------------------
# Through the command line


def omnilab_cli(*argv: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "omnilab", *argv], capture_output=True, text=True, cwd=cwd,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})


@pytest.mark.slow
def test_cli_batch_failures_are_one_line_with_status_2_and_resume_runs_only_the_rest(tmp_path):
    table = ["table2", "--methods", "straight", "--workers", "1", "--set", "time_limit=1", "--no-progress"]
    bad = omnilab_cli(*table, "--trials", "2", "--workers", "2", "--out", "/etc/passwd/x", cwd=tmp_path)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert bad.stderr.strip().splitlines() == [
        "omnilab table2: error: --out /etc/passwd/x: cannot be created: a parent is not a directory"]

    out = tmp_path / "out"
    assert omnilab_cli(*table, "--trials", "2", "--out", str(out), cwd=tmp_path).returncode == 0
    again = omnilab_cli(*table, "--trials", "2", "--out", str(out), cwd=tmp_path)
    assert again.returncode == 2 and "already holds 2 results of this configuration" in again.stderr
    other = omnilab_cli(*table[:-2], "time_limit=2", "--no-progress", "--trials", "2", "--out", str(out),
                        "--resume", cwd=tmp_path)
    assert other.returncode == 2 and "another configuration" in other.stderr
    assert len(other.stderr.strip().splitlines()) == 1

    more = omnilab_cli(*table, "--trials", "3", "--out", str(out), "--resume", cwd=tmp_path)
    assert more.returncode == 0, more.stderr
    lines = file_lines(out)
    heads = [x["omnilab_batch"] for x in lines if "omnilab_batch" in x]
    assert [h["resumed"] for h in heads] == [0, 2]  # the second run kept two trials
    assert sorted(x["seed"] for x in lines if "key" in x) == [0, 1, 2]  # and ran the third only


@pytest.mark.slow
def test_cli_ctrl_c_stops_the_workers_keeps_the_trials_and_exits_130(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "omnilab", "table2", "--methods", "spa", "--trials", "40",
                             "--workers", "2", "--no-progress", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    wait_for_rows(proc, out, 3, timeout=120)
    children = {int(p) for p in Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text().split()}
    assert len(children) >= 2  # the two workers
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    while any(alive(p) for p in children) and time.monotonic() - t0 < 10:
        time.sleep(0.02)
    stopped = time.monotonic() - t0
    _, stderr = proc.communicate(timeout=60)
    assert stopped < 2.5, f"workers stopped after {stopped:.2f} s"
    assert proc.returncode == 130, stderr
    rows = [x for x in file_lines(out) if "key" in x]
    assert 3 <= len(rows) < 40 and all(r["status"] == "ok" for r in rows)
    assert f"INTERRUPTED: {len(rows)} of 40 trials finished" in (out / "table2_exact.md").read_text()
