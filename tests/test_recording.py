"""Recordings read back with their own libraries: Rerun (.rrd) and MCAP."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from rerun.chunk import RrdReader

from hexapod.cli import main
from hexapod.observers.outputs import read_timeseries

SAMPLES = 300  # 0.3 s at 1 kHz (output.rate_hz)
SCENE = 30  # 0.3 s at 100 Hz (output.scene_rate_hz)
SHORT = ["--set", "simulation.duration_s=0.3", "--set", "simulation.dt_s=2e-5"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("rec") / "run"
    assert main(["run", *SHORT, "--quiet", "--out", str(out)]) == 0
    return out


def _rrd(path):
    """entity path -> (temporal row count, static?, chunks) of a .rrd file."""
    entities: dict[str, dict] = {}
    for chunk in RrdReader(path).stream():
        e = entities.setdefault(chunk.entity_path, {"rows": 0, "static": False, "chunks": []})
        if chunk.is_static:
            e["static"] = True
        else:
            e["rows"] += chunk.num_rows
            e["chunks"].append(chunk)
    return entities


def _column(chunks, component):
    out = []
    for c in chunks:
        batch = c.to_record_batch()
        names = batch.schema.names
        name = next(n for n in names if n.endswith(component))
        out += batch.column(names.index(name)).to_pylist()
    return out


def test_rerun_recording_entities_counts_and_blueprint(run_dir):
    rrd = run_dir / "run.rrd"
    reader = RrdReader(rrd)
    assert len(reader.recordings()) == 1 and len(reader.blueprints()) == 1
    ent = _rrd(rrd)
    scene = ["/world/robot/legs", "/world/robot/segments", "/world/robot/contacts",
             "/world/robot/ground_forces", "/world/traces/hips", "/world/traces/knees",
             "/world/traces/toes"]  # fmt: skip
    for path in scene:
        assert ent[path]["rows"] == SCENE, path
    per_sample = ["/plots/gait", "/plots/power"]
    for i in range(1, 7):
        per_sample += [f"/plots/joints/L{i}/{j}" for j in ("hip", "knee", "ankle")]
        per_sample += [f"/plots/torques/L{i}/{j}" for j in ("hip", "knee", "ankle")]
        per_sample += [f"/plots/feet/L{i}/{q}" for q in ("fz", "fx", "depth")]
        per_sample += [f"/plots/hips/L{i}/{a}" for a in ("x", "z")]
    for path in per_sample:
        assert ent[path]["rows"] == SAMPLES, path
    for path in ("/world/ground", "/world/planned_toe_paths", "/info/scenario", "/info/metrics"):
        assert ent[path]["static"], path


def test_rerun_values_are_the_csv_values(run_dir):
    columns, data = read_timeseries(run_dir / "timeseries.csv")
    ent = _rrd(run_dir / "run.rrd")
    q = np.array(_column(ent["/plots/joints/L2/knee"]["chunks"], "scalars"))
    np.testing.assert_allclose(q[:, 0], data[:, columns.index("L2.q2")], rtol=1e-9)
    np.testing.assert_allclose(q[:, 1], data[:, columns.index("L2.q2_des")], rtol=1e-9)
    tau = np.array(_column(ent["/plots/torques/L5/hip"]["chunks"], "scalars"))
    np.testing.assert_allclose(tau[:, 0], data[:, columns.index("L5.tau1")], rtol=1e-9)
    assert np.all(tau[:, 2] == 400.0) and np.all(tau[:, 3] == -400.0)
    fz = np.array(_column(ent["/plots/feet/L3/fz"]["chunks"], "scalars"))
    np.testing.assert_allclose(fz[:, 1], data[:, columns.index("L3.toe_fz")], rtol=1e-9)
    times = []
    for c in ent["/plots/power"]["chunks"]:
        times += c.to_record_batch().column("sim_time").to_pylist()
    t = np.array([x.total_seconds() if hasattr(x, "total_seconds") else x for x in times])
    if t.max() > 10:  # nanoseconds
        t = t * 1e-9
    np.testing.assert_allclose(t, data[:, 0], atol=1e-9)


def _mcap(path):
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        topics = {c.topic: (summary.schemas[c.schema_id], c) for c in summary.channels.values()}
        counts = {c.topic: summary.statistics.channel_message_counts.get(c.id, 0)
                  for c in summary.channels.values()}  # fmt: skip
        compressions = {ci.compression for ci in summary.chunk_indexes}
        messages: dict[str, list] = {}
        for _schema, channel, message in reader.iter_messages(topics=["/joints", "/power"]):
            messages.setdefault(channel.topic, []).append(message)
    return topics, counts, compressions, messages


def test_mcap_channels_schemas_counts_and_values(run_dir):
    topics, counts, compressions, messages = _mcap(run_dir / "run.mcap")
    assert compressions == {"zstd"}
    assert topics["/tf"][0].name == "foxglove.FrameTransforms"
    assert topics["/robot"][0].name == topics["/contacts"][0].name == "foxglove.SceneUpdate"
    for topic in ("/joints", "/torques", "/contact_forces", "/hips", "/power"):
        schema, channel = topics[topic]
        assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
        assert counts[topic] == SAMPLES, topic
    assert counts["/tf"] == counts["/contacts"] == SCENE
    assert counts["/robot"] == counts["/scenario"] == counts["/metrics"] == 1
    joints_schema = json.loads(topics["/joints"][0].data)
    assert set(joints_schema["properties"]["L1"]["properties"]) == {"hip", "knee", "ankle"}
    columns, data = read_timeseries(run_dir / "timeseries.csv")
    for k in (0, 123, SAMPLES - 1):
        msg = messages["/joints"][k]
        body = json.loads(msg.data)
        assert msg.log_time == round(data[k, 0] * 1e9)
        # the CSV holds 10 significant digits, the recordings the full double
        assert body["L4"]["ankle"]["q"] == pytest.approx(data[k, columns.index("L4.q3")], 1e-9)
        q_des = data[k, columns.index("L6.q1_des")]
        assert body["L6"]["hip"]["q_des"] == pytest.approx(q_des, rel=1e-9)


def test_no_record_writes_only_csv_and_json(tmp_path):
    assert main(["run", *SHORT, "--quiet", "--no-record", "--out", str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "metrics.json", "scenario.yaml", "timeseries.csv"]  # fmt: skip


def test_a_run_stopped_half_way_leaves_readable_recordings(tmp_path):
    out = tmp_path / "run"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "hexapod.cli", "run", "--set", "simulation.duration_s=6",
         "--set", "simulation.dt_s=2e-5", "--quiet", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
    )  # fmt: skip
    csv = out / "timeseries.csv"
    deadline = time.time() + 240
    while time.time() < deadline:  # wait until a good part of the run is on disk
        if csv.is_file() and csv.stat().st_size > 1_500_000:
            break
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err.decode()
    assert b"interrupted" in err and b"Traceback" not in err
    columns, data = read_timeseries(csv)
    n = data.shape[0]
    assert 250 <= n < 6000
    ent = _rrd(out / "run.rrd")
    assert ent["/plots/power"]["rows"] == n
    _, counts, _, _ = _mcap(out / "run.mcap")
    assert counts["/joints"] == n and counts["/tf"] == (n + 9) // 10
    assert json.loads((out / "metrics.json").read_text())["status"] == "interrupted"


def test_view_opens_the_recording_in_the_viewer(tmp_path, run_dir, monkeypatch):
    fake = tmp_path / "bin" / "rerun"
    fake.parent.mkdir()
    log = tmp_path / "argv.txt"
    fake.write_text(f'#!/bin/sh\necho "$@" > {log}\n')
    fake.chmod(0o755)
    monkeypatch.setenv("PATH", f"{fake.parent}{os.pathsep}{os.environ['PATH']}")
    assert main(["view", str(run_dir)]) == 0
    assert log.read_text().strip() == str(run_dir / "run.rrd")
    assert main(["view", str(tmp_path)]) == 2  # no recording there


def test_rerun_tooling_verifies_the_recording(run_dir, tmp_path):
    """`rerun rrd verify` loads and interprets every store (data and blueprint)."""
    rerun = Path(sys.executable).with_name("rerun")
    env = {**os.environ, "HOME": str(tmp_path), "XDG_CONFIG_HOME": str(tmp_path / "config"),
           "XDG_DATA_HOME": str(tmp_path / "data"), "RERUN_ANALYTICS": "0"}  # fmt: skip
    out = subprocess.run([str(rerun), "rrd", "verify", str(run_dir / "run.rrd")],
                         capture_output=True, text=True, env=env, timeout=120)  # fmt: skip
    assert out.returncode == 0, out.stdout + out.stderr
    assert "verified without error" in out.stdout + out.stderr
