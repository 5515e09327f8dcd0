"""`hexapod recover` refuses what it must not touch, and an interrupted run says how far it got.

A run still being written holds an exclusive lock (flock) on its scenario.yaml: recover
refuses it (exit 2) and changes nothing. A run whose metrics.json says its recordings were
closed whole (ok, diverged, interrupted, io_error with whole recordings, or a status it does
not know) is refused without --force: recover would replace full-precision recordings with
ones rebuilt from the CSV's 10 significant digits. Without metrics.json (a hard kill),
status "killed" (recovered before) or an io_error that left them cut, it recovers.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import signal

import pytest

from hexapod import runner
from hexapod.cli import main
from hexapod.observers.outputs import read_timeseries
from hexapod.runner import RunInProgress, recover, run_to_dir
from hexapod.scenario import scenario_from_dict

SHORT = ["simulation.duration_s=0.2"]


def _scenario(*overrides: str):
    return scenario_from_dict({}, [*SHORT, *overrides])


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("recover") / "run"
    assert run_to_dir(_scenario(), out).status == "ok"
    return out


@pytest.fixture
def run_copy(finished_run, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(finished_run, out)
    return out


def _files(out):
    return {p.name: p.read_bytes() for p in sorted(out.iterdir()) if p.is_file()}


def test_recover_refuses_a_run_still_being_written(tmp_path, capsys):
    """A recover started while the run goes (here from its progress callback, so at a known
    moment) is refused and touches nothing; the run ends whole."""
    out = tmp_path / "live"
    seen = []

    def progress(fraction, t):
        if not seen and fraction > 0.3:
            before = _files(out)
            seen.append(main(["recover", str(out)]))
            seen.append(capsys.readouterr().err)
            after = _files(out)  # meanwhile the run's writer threads append (or create)
            seen.append("metrics.json" not in after
                        and all(after[k].startswith(v) for k, v in before.items()))  # fmt: skip

    outcome = run_to_dir(_scenario(), out, progress)
    assert outcome.status == "ok"
    code, err, untouched = seen
    assert code == 2 and untouched
    assert err.startswith(f"hexapod: error: {out}/ is still being written by a run")
    assert "Traceback" not in err
    assert json.loads((out / "metrics.json").read_text())["status"] == "ok"
    with pytest.raises(RunInProgress):  # the lock is the run's: released at its end
        with runner.hold_run_lock(out):
            recover(out, force=True)
    assert recover(out, force=True)[0] == round(0.2 * 1000)


def test_two_recovers_of_one_folder_do_not_overlap(run_copy):
    with runner.hold_run_lock(run_copy):
        with pytest.raises(RunInProgress, match="still being written"):
            recover(run_copy, force=True)
    assert recover(run_copy, force=True)[0] == 200


def test_without_fcntl_the_check_is_skipped(run_copy, monkeypatch):
    monkeypatch.setattr(runner, "fcntl", None)
    with runner.hold_run_lock(run_copy):
        assert recover(run_copy, force=True)[0] == 200


def test_recover_of_a_finished_run_needs_force(run_copy, capsys):
    before = _files(run_copy)
    assert main(["recover", str(run_copy)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f'hexapod: error: {run_copy}/ ended (metrics.json: status "ok")')
    assert "--force" in err and "Traceback" not in err
    assert _files(run_copy) == before  # nothing rewritten
    assert main(["recover", "--force", str(run_copy)]) == 0
    after = _files(run_copy)
    assert after["run.rrd"] != before["run.rrd"] and after["run.mcap"] != before["run.mcap"]
    assert after["metrics.json"] == before["metrics.json"]  # the run's own metrics kept


@pytest.mark.parametrize(
    "metrics,allowed",
    [
        (None, True),  # killed hard: the case recover is for
        ({"status": "killed", "simulated_s": 0.1}, True),  # recovered before
        ({"status": "io_error", "error": "x", "recordings_whole": False}, True),
        ({"status": "io_error", "error": "x"}, True),  # older run: not known to be whole
        ({"status": "io_error", "error": "x", "recordings_whole": True}, False),
        ({"status": "error", "error": "RuntimeError: x"}, True),  # an unexpected exception
        ({"status": "interrupted", "simulated_s": 0.1}, False),
        ({"status": "diverged", "error": "x", "simulated_s": 0.1}, False),
        ({"status": "ok"}, False),
        ({"status": "some future status"}, False),
        ("{not json", False),
        ([1, 2], False),
    ],
)
def test_which_runs_recover_rewrites_without_force(run_copy, metrics, allowed):
    path = run_copy / "metrics.json"
    if metrics is None:
        path.unlink()
    else:
        path.write_text(metrics if isinstance(metrics, str) else json.dumps(metrics))
    before = _files(run_copy)
    if allowed:
        assert recover(run_copy) == (200, pytest.approx(0.199), ["run.rrd", "run.mcap"])
        expect = {"status": "killed", "simulated_s": 0.199} if metrics is None else metrics
        assert json.loads(path.read_text()) == expect
    else:
        with pytest.raises(ValueError, match="--force"):
            recover(run_copy)
        assert _files(run_copy) == before
        assert recover(run_copy, force=True)[0] == 200
        assert path.read_text() == before["metrics.json"].decode()  # kept as it was


def test_an_io_error_says_whether_the_recordings_are_whole(tmp_path):
    (tmp_path / "run.rrd").write_bytes(b"")
    cut = runner._io_failure(tmp_path, [], OSError(errno.EIO, "Input/output error"))
    assert cut.metrics["recordings_whole"] is False
    full = OSError(errno.ENOSPC, "the disk is nearly full (1.00 MiB free, ...)")
    assert runner._io_failure(tmp_path, [], full).metrics["recordings_whole"] is True
    (tmp_path / "run.rrd").unlink()
    assert "recordings_whole" not in runner._io_failure(tmp_path, [], full).metrics


def test_an_interrupted_run_reports_the_simulated_time_reached(tmp_path):
    out = tmp_path / "r"
    sent = []

    def progress(fraction, t):
        if not sent and fraction > 0.4:
            sent.append(t)
            os.kill(os.getpid(), signal.SIGINT)  # caught by the run loop, between chunks

    outcome = run_to_dir(_scenario("simulation.duration_s=0.5"), out, progress)
    assert outcome.status == "interrupted"
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics == outcome.metrics and metrics["status"] == "interrupted"
    _, data = read_timeseries(out / "timeseries.parquet")  # closed whole by the interrupt
    # the loop stopped after the last sample logged, less than a sample period (1 ms) later
    # (the time of that sample is what an interrupt outside the loop reports)
    last = data[-1, 0]
    assert last < metrics["simulated_s"] <= last + 1e-3 + 1e-9
    assert sent[0] <= metrics["simulated_s"] < 0.5


def test_an_interrupt_before_the_first_step_reports_zero(tmp_path, monkeypatch):
    from hexapod.observers import recording

    def interrupted(self, *args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(recording.McapSink, "__init__", interrupted)
    outcome = run_to_dir(_scenario(), tmp_path / "r")
    assert outcome.status == "interrupted"
    assert json.loads((tmp_path / "r" / "metrics.json").read_text()) == {
        "status": "interrupted", "simulated_s": 0.0}  # fmt: skip


@pytest.fixture(scope="module")
def finished_csv_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("recover") / "run"
    assert run_to_dir(_scenario("output.timeseries=csv"), out).status == "ok"
    return out


@pytest.mark.parametrize("window", [1 << 20, 4000, 7000])  # the whole file, or 1 or 2 rows
def test_the_time_of_the_last_sample_is_read_from_the_end_of_the_csv(finished_csv_run, window):
    _, data = read_timeseries(finished_csv_run / "timeseries.csv")
    assert runner._last_sample_time(finished_csv_run / "timeseries.csv", window) == data[-1, 0]


def test_a_hard_killed_csv_run_is_recovered_from_its_whole_rows(finished_csv_run, tmp_path,
                                                                capsys):  # fmt: skip
    """SIGKILL mid-write: no metrics.json, the CSV's last row torn; recover rebuilds the
    recordings from the whole rows and says the source."""
    out = tmp_path / "run"
    shutil.copytree(finished_csv_run, out)
    (out / "metrics.json").unlink()
    csv = out / "timeseries.csv"
    text = csv.read_bytes()
    csv.write_bytes(text[: len(text) - 37])  # the last row cut short
    _, whole = read_timeseries(finished_csv_run / "timeseries.csv")
    assert main(["recover", str(out)]) == 0
    said = capsys.readouterr().out
    assert f"from timeseries.csv: {whole.shape[0] - 1} samples" in said
    assert json.loads((out / "metrics.json").read_text())["status"] == "killed"


def test_a_parquet_file_without_its_footer_is_named_not_read(run_copy, capsys):
    """A Parquet run killed hard leaves the file without its footer: recover says so and
    what keeps rows through a hard kill (exit 2, no traceback), and changes nothing."""
    (run_copy / "metrics.json").unlink()
    series = run_copy / "timeseries.parquet"
    series.write_bytes(series.read_bytes()[:-4096])
    before = _files(run_copy)
    assert main(["recover", str(run_copy)]) == 2
    err = capsys.readouterr().err
    assert "timeseries.parquet cannot be read as Parquet" in err and "killed hard" in err
    assert "output.timeseries: csv" in err and "Traceback" not in err
    assert _files(run_copy) == before


def test_a_run_without_recordings_is_rebuilt_without_force(run_copy, capsys):
    """--no-record, output.rerun: false (or a recording deleted): only what is missing is
    written, whole recordings are left as they are, and no --force is needed, as `hexapod
    view` suggests for such a run."""
    mcap = (run_copy / "run.mcap").read_bytes()
    (run_copy / "run.rrd").unlink()  # a run made with output.rerun: false
    assert main(["view", str(run_copy)]) == 2
    assert f"hexapod recover {run_copy}" in capsys.readouterr().err
    assert main(["recover", str(run_copy)]) == 0
    assert "run.rrd rewritten from timeseries.parquet" in capsys.readouterr().out
    assert (run_copy / "run.rrd").stat().st_size > 0
    assert (run_copy / "run.mcap").read_bytes() == mcap  # the whole one untouched
    (run_copy / "run.rrd").unlink()
    (run_copy / "run.mcap").unlink()  # --no-record: both
    assert recover(run_copy)[2] == ["run.rrd", "run.mcap"]


@pytest.mark.parametrize("code", [errno.EBADF, errno.ENOSYS, errno.ENOLCK, errno.EACCES])
def test_a_file_system_without_locks_runs_unlocked(tmp_path, monkeypatch, code):
    """NFS refuses flock on a file not open for writing (EBADF), Lustre without the flock
    option says ENOSYS: the run goes on unlocked (it used to fail with an I/O error and
    leave a folder holding an empty scenario.yaml). The lock is taken once scenario.yaml
    is written and closed (on NFS, closing another handle would drop it)."""
    seen = []

    def flock(fd, op):
        seen.append(os.fstat(fd).st_size)  # scenario.yaml as it is when it is locked
        raise OSError(code, os.strerror(code))

    monkeypatch.setattr(runner.fcntl, "flock", flock)
    outcome = run_to_dir(_scenario(), tmp_path / "r")
    assert outcome.status == "ok" and (tmp_path / "r" / "metrics.json").is_file()
    assert seen == [(tmp_path / "r" / "scenario.yaml").stat().st_size] and seen[0] > 0


def test_an_unexpected_exception_closes_the_run_and_says_so(tmp_path, monkeypatch):
    """A bug (not an I/O error) in the middle of a run: it is raised, but the writer
    threads are stopped, the files closed and metrics.json says what happened (it used to
    leave the threads running and no metrics.json); recover then rebuilds the recordings."""
    import threading

    from hexapod.observers.outputs import CsvSink

    calls = []
    write = CsvSink.write

    def failing(self, rows):
        calls.append(len(rows))
        if len(calls) == 3:
            raise RuntimeError("a bug in a sink")
        write(self, rows)

    monkeypatch.setattr(CsvSink, "write", failing)
    out = tmp_path / "r"
    with pytest.raises(RuntimeError, match="a bug in a sink"):
        run_to_dir(_scenario("simulation.duration_s=1.0", "output.timeseries=csv"), out)
    assert not [t for t in threading.enumerate() if t.name.startswith("hexapod-")]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics == {"status": "error", "error": "RuntimeError: a bug in a sink"}
    monkeypatch.setattr(CsvSink, "write", write)
    samples, _, written = recover(out)
    assert samples == sum(calls[:2]) and written == ["run.rrd", "run.mcap"]  # the CSV written
