"""The executor layer: identical results on any executor, failures reported, cases streamed."""

from __future__ import annotations

import itertools
import json
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import pytest

from benchmarks.cli import main
from benchmarks.parallel import ExecutorSpec, SweepFailed, Workers, case_key, open_workers, run_cases
from benchmarks.table2 import Case, run_case

distributed = pytest.importorskip("distributed")
# A LocalCluster without a dashboard still opens an HTTP server, on 8787 when free.
pytestmark = pytest.mark.filterwarnings("ignore:Port 8787 is already in use:UserWarning")

TABLE2 = [
    "table2",
    "--preset",
    "paper",
    "--seeds",
    "2",
    "--experiments",
    "exp1,exp3",
    "--payloads",
    "m2",
    "--estimators",
    "algebraic,rls",
]
VIBRATION = ["vibration", "--controllers", "open_loop,adaptive:algebraic", "--scenarios", "exp1", "--seeds", "1"]


@pytest.fixture(scope="module")
def cluster():
    with (
        distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None) as lc,
        distributed.Client(lc) as client,
    ):
        yield lc, client


@pytest.mark.parametrize(
    "command,files",
    [
        (TABLE2, ("table2.csv", "table2_summary.csv")),
        (VIBRATION, ("vibration.csv", "vibration_summary.csv")),
    ],
    ids=["table2", "vibration"],
)
def test_a_dask_cluster_writes_the_same_csvs_as_one_process(cluster, tmp_path, command, files):
    lc, client = cluster
    one, dask = tmp_path / "jobs1", tmp_path / "dask"
    assert main([*command, "--jobs", "1", "--no-progress", "--out", str(one)]) == 0
    assert main([*command, "--scheduler", lc.scheduler_address, "--no-progress", "--out", str(dask)]) == 0
    for name in files:
        assert (one / name).read_bytes() == (dask / name).read_bytes(), name
    # the cases really ran on both of the cluster's workers
    executed = client.run(lambda dask_worker: dask_worker.state.executed_count)
    assert len(executed) == 2 and all(n > 0 for n in executed.values()), executed


def _cases(seeds: range, estimators: tuple[str, ...] = ("algebraic",)) -> list[Case]:
    return [Case("exp3", "m2", (seed,), 1.0, estimators) for seed in seeds]


@pytest.mark.parametrize("where", ["one process", "two processes", "dask"])
def test_a_case_that_raises_is_reported_with_its_key_and_traceback_and_the_others_finish(cluster, tmp_path, where):
    lc, _ = cluster
    spec = {
        "one process": ExecutorSpec(jobs=1),
        "two processes": ExecutorSpec(jobs=2),
        "dask": ExecutorSpec(scheduler=lc.scheduler_address),
    }[where]
    cases = _cases(range(2)) + [Case("exp3", "m2", (7,), 1.0, ("kalman9",))] + _cases(range(2, 4))
    with pytest.raises(SweepFailed) as info:
        run_cases(run_case, cases, spec, out=tmp_path, progress=False)
    (failure,) = info.value.failures
    assert '"seeds":[7]' in failure.key and '"kalman9"' in failure.key
    assert "kalman9" in failure.error and "Traceback" in failure.traceback and "estimators" in failure.traceback
    assert "case benchmarks.table2.run_case:" in info.value.report()
    # every other case finished and was journaled, so --resume reruns only the failed one
    lines = (tmp_path / "cases.jsonl").read_text().splitlines()
    assert sorted(json.loads(line)["key"].split('"seeds":[')[1][0] for line in lines[1:]) == ["0", "1", "2", "3"]


def test_resume_runs_only_the_cases_not_journaled(tmp_path):
    cases = _cases(range(3))
    first = run_cases(run_case, cases, ExecutorSpec(), out=tmp_path, progress=False)
    calls = []

    def counted(case):  # run_case, counting its calls; journaled under run_case's keys
        calls.append(case)
        return run_case(case)

    def key(case):
        return case_key(run_case, case)

    more = _cases(range(5))
    resumed = run_cases(counted, more, ExecutorSpec(), key=key, out=tmp_path, resume=True, progress=False)
    assert [c.seeds for c in calls] == [(3,), (4,)]
    assert resumed[:3] == first
    fresh = run_cases(run_case, more, ExecutorSpec(), out=tmp_path / "fresh", progress=False)
    assert resumed == fresh
    # without --resume the journal starts again
    calls.clear()
    run_cases(counted, cases[:1], ExecutorSpec(), key=key, out=tmp_path, progress=False)
    assert len(calls) == 1 and len((tmp_path / "cases.jsonl").read_text().splitlines()) == 2


def test_a_line_cut_by_a_kill_is_dropped_on_resume(tmp_path):
    cases = _cases(range(2))
    run_cases(run_case, cases, ExecutorSpec(), out=tmp_path, progress=False)
    journal = tmp_path / "cases.jsonl"
    text = journal.read_text()
    journal.write_text(text[: len(text) - 40])  # the last case's line half-written
    out = run_cases(run_case, cases, ExecutorSpec(), out=tmp_path, resume=True, progress=False)
    assert out == run_cases(run_case, cases, ExecutorSpec(), progress=False)
    assert all(json.loads(line) for line in journal.read_text().splitlines())
    assert len(journal.read_text().splitlines()) == 3


def test_cases_are_streamed_not_built_up_front():
    """A billion cases: at most two per worker are drawn ahead of the finished ones."""
    drawn: list[int] = []
    calls: list[tuple[int, int]] = []

    def endless():
        for seed in itertools.count():
            drawn.append(seed)
            yield seed

    def fn(seed: int) -> int:
        calls.append((seed, len(drawn)))
        return 2 * seed

    with ThreadPoolExecutor(max_workers=2) as pool:
        workers = Workers(pool, 2, "two threads")
        out = run_cases(fn, itertools.islice(endless(), 40), workers, total=40, progress=False)
    assert out == [2 * s for s in range(40)]
    # when the k-th call starts, no more than k + 2 × 2 cases have been drawn
    started = sorted(n for _, n in calls)
    assert all(n <= k + 1 + 4 for k, n in enumerate(started)), started
    assert len(drawn) == 40
    # in this process, one at a time
    drawn.clear()
    calls.clear()
    with pytest.raises(_Stop):
        run_cases(_stop_after(fn, 5), itertools.islice(endless(), 10**9), ExecutorSpec(), total=10**9, progress=False)
    assert len(drawn) == 6


class _Stop(BaseException):
    pass


def _stop_after(fn, n):
    count = itertools.count()

    def wrapped(case):
        if next(count) == n:
            raise _Stop
        return fn(case)

    return wrapped


def test_jobs_are_capped_at_the_number_of_cases():
    with open_workers(ExecutorSpec(jobs=8), n_cases=3) as workers:
        assert workers.size == 3
    with open_workers(ExecutorSpec(jobs=8), n_cases=1) as workers:
        assert workers.size == 1 and workers.executor is None


def test_duplicate_keys_are_refused():
    with pytest.raises(ValueError, match="same key"):
        run_cases(run_case, _cases([0, 0]), ExecutorSpec(), progress=False)


@pytest.mark.parametrize("bad", [0, -1, True, 1.5])
def test_executor_spec_checks_jobs(bad):
    with pytest.raises(ValueError, match="jobs"):
        ExecutorSpec(jobs=bad)


def test_an_unreachable_scheduler_is_a_usage_error(tmp_path, capsys):
    status = main([*TABLE2, "--scheduler", "tcp://127.0.0.1:9", "--no-progress", "--out", str(tmp_path / "o")])
    assert status == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "tcp://127.0.0.1:9" in err[0] and "cannot reach" in err[0]
    assert not (tmp_path / "o").exists()


# ---------------------------------------------------------------------------- resume after a kill
KILLED = [
    "table2",
    "--preset",
    "paper",
    "--seeds-per-case",
    "1",
    "--seeds",
    "6",
    "--experiments",
    "exp1",
    "--payloads",
    "m1,m2",
    "--estimators",
    "algebraic,rls",
]


def test_a_sweep_killed_mid_run_resumes_to_the_same_tables(tmp_path, capsys):
    out = tmp_path / "killed"
    journal = out / "cases.jsonl"
    command = [sys.executable, "-m", "benchmarks.cli", *KILLED, "--jobs", "1", "--no-progress", "--out", str(out)]
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if journal.exists() and journal.read_bytes().count(b"\n") >= 1 + 3:
                break
            time.sleep(0.01)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL, "the sweep finished before it could be killed"
    # finished cases: complete lines after the header (a kill mid-write leaves a partial last line,
    # which --resume drops)
    done = journal.read_bytes().count(b"\n") - 1
    assert 3 <= done < 12
    assert not (out / "table2.csv").exists() and list(out.glob(".incomplete-*"))  # nothing half-written in place
    capsys.readouterr()
    assert main([*KILLED, "--jobs", "1", "--no-progress", "--resume", "--out", str(out)]) == 0
    assert f"resumed {done} of 12 cases from" in capsys.readouterr().err
    assert not list(out.glob(".incomplete-*"))
    fresh = tmp_path / "fresh"
    assert main([*KILLED, "--jobs", "2", "--no-progress", "--out", str(fresh)]) == 0
    for name in ("table2.csv", "table2_summary.csv"):
        assert (out / name).read_bytes() == (fresh / name).read_bytes(), name


def test_the_command_exits_non_zero_on_a_failed_case_and_resume_reruns_it(tmp_path, capsys, monkeypatch):
    import benchmarks.table2 as table2

    args = ["table2", "--preset", "paper", "--seeds-per-case", "1", "--seeds", "3", "--experiments", "exp3"]
    args += ["--payloads", "m2", "--estimators", "algebraic"]
    out = tmp_path / "o"
    assert main([*args, "--jobs", "1", "--no-progress", "--out", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file() and p.name != "cases.jsonl"}
    real = table2.run_case

    def flaky(case):
        if 1 in case.seeds:
            raise RuntimeError("injected failure in seed 1")
        return real(case)

    # a case's journal key names its function: flaky's cases must be run_case's for resume to reuse them
    flaky.__module__, flaky.__qualname__ = real.__module__, real.__qualname__
    monkeypatch.setattr(table2, "run_case", flaky)
    assert main([*args, "--jobs", "1", "--no-progress", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "1 of 3 cases failed" in err and '"seeds":[1]' in err and "RuntimeError: injected failure in seed 1" in err
    assert "in flaky" in err  # the worker's traceback
    # the previous run's outputs are untouched; the two good cases are journaled
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file() and p.name != "cases.jsonl"} == before
    assert len((out / "cases.jsonl").read_text().splitlines()) == 1 + 2
    monkeypatch.setattr(table2, "run_case", real)
    assert main([*args, "--jobs", "1", "--no-progress", "--resume", "--out", str(out)]) == 0
    assert "resumed 2 of 3 cases from" in capsys.readouterr().err
    assert (out / "table2.csv").read_bytes() == before["table2.csv"]


def test_sigterm_stops_a_sweep_cleanly(tmp_path):
    """SIGTERM runs the command's clean-up: no temporary folder is left, the journal is kept."""
    out = tmp_path / "term"
    journal = out / "cases.jsonl"
    command = [sys.executable, "-m", "benchmarks.cli", *KILLED, "--jobs", "1", "--no-progress", "--out", str(out)]
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if journal.exists() and len(journal.read_bytes().splitlines()) >= 1 + 1:
                break
            time.sleep(0.01)
        proc.send_signal(signal.SIGTERM)
    finally:
        proc.wait(timeout=30)
    assert proc.returncode == 128 + signal.SIGTERM
    assert not list(out.glob(".incomplete-*")) and not (out / "table2.csv").exists()
    assert len(journal.read_bytes().splitlines()) >= 2
