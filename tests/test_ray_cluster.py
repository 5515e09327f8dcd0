"""A sweep on a real Ray cluster of two nodes, started as a user starts one (issue 14, 9).

``ray start --head`` and a second ``ray start --address=...`` node, each with its own temp
folder and a custom resource, on this machine; the sweep joins with ``--address``. Its table
must equal the local backend's, and the tasks must have run on both nodes (each row of
``results.jsonl`` records its Ray node). Starting two nodes takes 10-30 s, so the test runs
only with ``HEXAPOD_TEST_RAY_CLUSTER=1``. The README gives the recipe for several machines.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from hexapod import vocabulary as V

pytestmark = pytest.mark.skipif(
    os.environ.get("HEXAPOD_TEST_RAY_CLUSTER") != "1",
    reason="starts a 2-node Ray cluster (10-30 s): set HEXAPOD_TEST_RAY_CLUSTER=1",
)
HEXAPOD = [sys.executable, "-m", "hexapod"]
RAY = str(Path(sys.executable).with_name("ray"))
MACHINE = {"attempts", *V.MACHINE_DEPENDENT}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ours(tag: str) -> list[int]:
    """PIDs of the processes of this test's cluster (their command lines hold its folder)."""
    import psutil

    pids = []
    for p in psutil.process_iter(["pid", "cmdline"]):
        try:
            if any(tag in part for part in p.info["cmdline"] or []):
                pids.append(p.info["pid"])
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
    return pids


@pytest.fixture
def cluster(tmp_path):
    """Two Ray nodes on this machine (1 CPU each, custom resources), HOME in tmp_path; each
    node works in a folder of its own (``<tmp_path>/disk-head``, ``disk-second``: its
    workers' current folder, as a machine's own disk would be), yielded third."""
    import psutil

    pytest.importorskip("ray")
    port = _free_port()
    env = {**os.environ, "HOME": str(tmp_path / "home"), "RAY_AUTH_MODE": "disabled",
           "RAY_USAGE_STATS_ENABLED": "0"}  # fmt: skip
    (tmp_path / "home").mkdir()
    import tempfile

    # a short folder: Ray's unix socket paths below it must stay under 108 bytes
    short = Path(tempfile.mkdtemp(prefix="hxray-", dir="/tmp"))
    tag = str(short / "r-")
    log = (short / "start.log").open("w")
    common = ["--num-cpus=1", "--disable-usage-stats", "--block"]
    disks = {n: tmp_path / f"disk-{n}" for n in ("head", "second")}
    for d in disks.values():
        d.mkdir()
    starters = [
        subprocess.Popen([RAY, "start", "--head", f"--port={port}", f"--temp-dir={tag}head",
                          "--include-dashboard=false", '--resources={"head_node": 1}', *common],
                         env=env, cwd=disks["head"],
                         stdout=log, stderr=subprocess.STDOUT),
    ]  # fmt: skip
    address = f"127.0.0.1:{port}"
    try:
        _wait_for(lambda: _nodes(address, env) >= 1, 90)
        starters.append(
            subprocess.Popen([RAY, "start", f"--address={address}", f"--temp-dir={tag}second",
                              '--resources={"second_node": 1}', *common], env=env,
                             cwd=disks["second"], stdout=log, stderr=subprocess.STDOUT)
        )  # fmt: skip
        _wait_for(lambda: _nodes(address, env) >= 2, 90)
        yield address, env, disks
    finally:
        for p in reversed(starters):  # `ray start --block` stops its node on SIGTERM
            p.send_signal(signal.SIGTERM)
        for p in starters:
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                p.kill()
        time.sleep(1)
        for pid in _ours(tag):  # anything left of this cluster, by its pid
            try:
                psutil.Process(pid).kill()
            except psutil.NoSuchProcess:
                pass
        log.close()
        shutil.rmtree(short, ignore_errors=True)


def _nodes(address: str, env: dict) -> int:
    out = subprocess.run([RAY, "status", f"--address={address}"], env=env, capture_output=True,
                         text=True, timeout=60)  # fmt: skip
    if out.returncode != 0 or "Active:" not in out.stdout:
        return 0
    active = out.stdout.split("Active:")[1].split("Pending:")[0]
    return active.count("node_")


def _wait_for(cond, timeout: float) -> None:
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout:
            raise TimeoutError("the Ray cluster did not come up")
        time.sleep(1)


def _rows(folder: Path) -> list[dict]:
    rows = [json.loads(line) for line in (folder / "results.jsonl").read_text().splitlines()]
    return sorted(rows, key=lambda r: r["index"])


def test_a_sweep_on_a_two_node_cluster_equals_the_local_one(tmp_path, cluster):
    address, env, disks = cluster
    f = tmp_path / "s.yaml"
    f.write_text(yaml.safe_dump({
        "name": "cluster", "grid": {"ankle.stiffness_Nm_rad": [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]},
        "set": {"simulation.duration_s": 0.3, "output.rerun": False, "output.mcap": False},
    }))  # fmt: skip
    # --out relative to the caller's folder, each run's folder kept: they come back from
    # the nodes (which work in folders of their own), issue 25, 15
    ray = subprocess.run([*HEXAPOD, "sweep", str(f), "--backend", "ray", "--address", address,
                          "--out", "ray", "--keep-runs", "--quiet"], env=env, cwd=tmp_path,
                         capture_output=True, text=True, timeout=600)  # fmt: skip
    assert ray.returncode == 0, ray.stderr[-2000:]
    local = subprocess.run([*HEXAPOD, "sweep", str(f), "--workers", "2", "--out",
                            str(tmp_path / "local"), "--quiet"], env=env,
                           capture_output=True, text=True, timeout=600)  # fmt: skip
    assert local.returncode == 0, local.stderr[-2000:]
    on_ray, on_local = _rows(tmp_path / "ray"), _rows(tmp_path / "local")
    assert [r["status"] for r in on_ray] == ["ok"] * 6
    strip = lambda rows: [{k: v for k, v in r["metrics"].items() if k not in MACHINE}  # noqa: E731
                          for r in rows]  # fmt: skip
    assert strip(on_ray) == strip(on_local)  # the same numbers, bit for bit
    assert len({r["node"] for r in on_ray}) == 2  # tasks ran on both nodes
    kept = sorted((tmp_path / "ray" / "runs").glob("*/metrics.json"))
    assert [json.loads(k.read_text())["status"] for k in kept] == ["ok"] * 6
    assert not any((d / "ray").exists() for d in disks.values())
    import pyarrow.parquet as pq

    drop = {"wall_s", "attempts"}
    tab = [pq.read_table(tmp_path / d / "results.parquet").to_pylist() for d in ("ray", "local")]
    assert [{k: v for k, v in r.items() if k not in drop} for r in tab[0]] == [
        {k: v for k, v in r.items() if k not in drop} for r in tab[1]
    ]


def test_compare_on_a_cluster_brings_every_run_folder_back(tmp_path, cluster):
    """Issue 25, 15: `compare --backend ray` wrote each run's folder on the node that ran it,
    so without a shared file system the caller's figures missed those runs. The nodes here
    work in folders of their own (the fixture), the caller in a third, `--out` relative to
    it: each run's files come back in its result and are written under the caller's
    --out; nothing is left on the nodes."""
    address, env, disks = cluster
    caller = tmp_path / "caller"
    caller.mkdir()
    scns = [str(Path(__file__).resolve().parents[1] / "scenarios" / f)
            for f in ("paper_motor_ankle.yaml", "paper_passive_ankle.yaml")]  # fmt: skip
    res = subprocess.run([*HEXAPOD, "compare", *scns, "--backend", "ray", "--address", address,
                          "--set", "simulation.duration_s=0.3", "--out", "cmp", "--quiet"],
                         env=env, cwd=caller, capture_output=True, text=True,
                         timeout=600)  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    names = ["paper_motor_ankle", "paper_passive_ankle"]
    for n in names:
        run = caller / "cmp" / n
        assert json.loads((run / "metrics.json").read_text())["status"] == "ok"
        for f in ("scenario.yaml", "timeseries.parquet", "run.rrd", "run.mcap"):
            assert (run / f).stat().st_size > 0, f
    for fig in ("torques", "hip_errors", "power"):  # every run is in every figure
        svg = (caller / "cmp" / f"{fig}.svg").read_text()
        assert all(n in svg for n in names), fig
    for d in disks.values():  # the nodes kept nothing (their scratch folders are removed)
        assert not (d / "cmp").exists() and not list(d.glob("hexapod-compare-*"))
