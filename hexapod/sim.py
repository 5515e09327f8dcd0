"""The simulation: wires planner -> controller -> plant (MuJoCo + soil) -> observers.

Input: a :class:`~hexapod.scenario.Scenario`. Output: a :class:`SimResult` with the sampled
timeseries (``output.rate_hz``), the metrics of :mod:`hexapod.observers.metrics` and the
scenario. Observers (``sinks``) receive the timeseries in chunks while the run goes, so a
run that stops early leaves its outputs readable.

The loop, per physics step of ``simulation.dt_s``::

    mj_step1            kinematics, mass matrix, bias and passive (spine) forces
    kernel.step         plan, control (ctrl), soil forces (qfrc_applied), metrics, log row
    mj_step2            actuation, acceleration, semi-implicit Euler integration
"""

from __future__ import annotations

import math
import signal
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import mujoco
import numpy as np
from hexapod_controllers.cascade import control_params

from hexapod.observers.metrics import compute_metrics
from hexapod.planner import MotionPlan
from hexapod.plant import kernel
from hexapod.plant.model import build_mjcf
from hexapod.plant.soil import soil_params
from hexapod.scenario import Scenario

CHUNK_SAMPLES = 250  # timeseries rows handed to the observers at a time
MAX_DEPTH_M = 0.05  # a point this deep in the soil means the run has diverged


class SimulationDiverged(RuntimeError):
    """The integration blew up. ``t`` is the simulated time [s] at detection."""

    def __init__(self, t: float, cause: str):
        self.t = t
        self.cause = cause
        super().__init__(f"simulation diverged at t = {t:.5f} s: {cause}")


class Sink(Protocol):
    def start(self, columns: tuple[str, ...], scenario: Scenario) -> None: ...
    def write(self, rows: np.ndarray) -> None: ...
    def close(self, metrics: dict[str, Any] | None) -> None: ...


def timeseries_columns(legs: int) -> tuple[str, ...]:
    cols = ["t"]
    for i in range(legs):
        cols += [f"L{i + 1}.{c}" for c in kernel.LEG_COLUMNS]
    return (*cols, *kernel.GLOBAL_COLUMNS)


@dataclass
class SimResult:
    scenario: Scenario
    columns: tuple[str, ...]
    data: np.ndarray  # (samples, columns), SI units
    metrics: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[:, self.columns.index(name)]

    @property
    def t(self) -> np.ndarray:
        return self["t"]


def analysis_window(scenario: Scenario) -> tuple[float, float]:
    """[t0, t1) over which metrics are taken: whole gait cycles after ``skip_cycles``."""
    cycle = scenario.locomotion.cycle_time_s
    duration = scenario.simulation.duration_s
    t0 = scenario.simulation.skip_cycles * cycle
    if t0 + cycle > duration + 1e-12:
        t0 = 0.0
    whole = math.floor((duration - t0) / cycle + 1e-9)
    t1 = t0 + whole * cycle if whole >= 1 else duration
    return t0, t1


class Simulation:
    """A compiled model and its initial state, ready to :meth:`run`."""

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        self.model = mujoco.MjModel.from_xml_string(build_mjcf(scenario))
        self.data = mujoco.MjData(self.model)
        m = self.model
        n = scenario.robot.legs
        name = lambda kind, s: mujoco.mj_name2id(m, kind, s)  # noqa: E731
        J, S, A, B = (mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_SITE,
                      mujoco.mjtObj.mjOBJ_ACTUATOR, mujoco.mjtObj.mjOBJ_BODY)  # fmt: skip
        ix = np.zeros((n, kernel.NIX), dtype=np.int64)
        for i in range(n):
            p = f"L{i + 1}_"
            for k, jn in enumerate(("body_x", "body_z", "hip", "knee", "ankle")):
                ix[i, kernel.IX_DOF + k] = m.jnt_dofadr[name(J, p + jn)]
            ix[i, kernel.IX_HEEL] = name(S, p + "heel")
            ix[i, kernel.IX_TOE] = name(S, p + "toe")
            for k, jn in enumerate(("hip", "knee", "ankle")):
                ix[i, kernel.IX_JNT + k] = name(J, p + jn)
                ix[i, kernel.IX_ACT + k] = name(A, p + jn)
        self.ix = ix
        # Geometry read back from the compiled model: the hips' nominal x.
        self.hip_x0 = np.array([m.body_pos[name(B, f"L{i + 1}_segment"), 0] for i in range(n)])
        self.plan = MotionPlan.from_scenario(scenario, self.hip_x0)
        self.plan.check_reach()
        self.soil = soil_params(scenario)
        self.control = control_params(scenario)
        self.initial_qpos, self.initial_qvel = self.planned_state(0.0)
        self.data.qpos[:] = self.initial_qpos
        self.data.qvel[:] = self.initial_qvel
        mujoco.mj_forward(m, self.data)

    def planned_state(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """qpos, qvel of the planned motion at time t (hips on plan, joints by IK)."""
        plan = self.plan.at(t)
        qpos = np.zeros(self.model.nq)
        qvel = np.zeros(self.model.nv)
        for k in range(5):
            dofs = self.ix[:, kernel.IX_DOF + k]
            if k == 0:
                qpos[dofs], qvel[dofs] = plan[:, 0] - self.hip_x0, plan[:, 2]
            elif k == 1:
                qpos[dofs], qvel[dofs] = plan[:, 1], plan[:, 3]
            else:
                qpos[dofs], qvel[dofs] = plan[:, 8 + k - 2], plan[:, 11 + k - 2]
        return qpos, qvel

    def run(self, sinks: list[Sink] = (), progress=None) -> SimResult:
        """Simulate ``simulation.duration_s``; observers get the timeseries in chunks.

        ``progress(fraction, t)`` is called about a hundred times. Raises
        :class:`SimulationDiverged` (after handing the observers every row so far).
        """
        scn, m, d = self.scenario, self.model, self.data
        n = scn.robot.legs
        h = scn.simulation.dt_s
        nsteps, decim = scn.steps, scn.steps_per_sample
        columns = timeseries_columns(n)
        buf = kernel.new_buffers(n, m.nv)
        chunk = np.zeros((CHUNK_SAMPLES, len(columns)))
        samples: list[np.ndarray] = []
        for s in sinks:
            s.start(columns, scn)
        t0_win, t1_win = analysis_window(scn)
        body_dofs = self.ix[:, kernel.IX_DOF]
        body_x_win = [np.nan, np.nan]
        win_steps = 0
        row = 0
        report_every = max(1, nsteps // 100)
        warn = d.warning
        bad_acc = warn[int(mujoco.mjtWarning.mjWARN_BADQACC)]
        bad_ctrl = warn[int(mujoco.mjtWarning.mjWARN_BADCTRL)]
        step1, step2, full_m, step = mujoco.mj_step1, mujoco.mj_step2, mujoco.mj_fullM, kernel.step
        qpos, qvel, site_xpos, xanchor = d.qpos, d.qvel, d.site_xpos, d.xanchor
        qfrc_bias, qfrc_passive, ctrl, qfrc_applied = (d.qfrc_bias, d.qfrc_passive, d.ctrl,
                                                        d.qfrc_applied)  # fmt: skip
        ix, phases, hip_x0, gp = self.ix, self.plan.phases, self.hip_x0, self.plan.gait_params
        sp, cp = self.soil, self.control
        contact, plan, meas, force = buf["contact"], buf["plan"], buf["meas"], buf["force"]
        work, rows, acc, mfull = buf["work"], buf["rows"], buf["acc"], buf["mfull"]
        # Ctrl-C / SIGTERM stop the run at the next sample, never inside an observer's write
        stop: list[int] = []
        handlers = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                handlers[sig] = signal.signal(sig, lambda signum, frame: stop.append(signum))
        wall0 = time.perf_counter()
        error: SimulationDiverged | KeyboardInterrupt | None = None
        k = 0
        try:
            for k in range(nsteps):
                t = k * h
                in_window = t0_win - 0.5 * h <= t < t1_win - 0.5 * h
                if in_window and win_steps == 0:
                    body_x_win[0] = float(np.mean(hip_x0 + qpos[body_dofs]))
                elif not in_window and win_steps and math.isnan(body_x_win[1]):
                    body_x_win[1] = float(np.mean(hip_x0 + qpos[body_dofs]))
                step1(m, d)
                full_m(m, d, mfull)
                log_row = row if k % decim == 0 else -1
                step(t, h, in_window, qpos, qvel, site_xpos, xanchor, mfull, qfrc_bias,
                     qfrc_passive, ctrl, qfrc_applied, ix, phases, hip_x0, gp, sp, cp,
                     contact, plan, meas, force, work, rows, acc, chunk, log_row)  # fmt: skip
                step2(m, d)
                if bad_acc.number or bad_ctrl.number:  # MuJoCo reset the state: stop now
                    self._check(t, warn, chunk[max(row - 1, 0)], qvel)
                win_steps += in_window
                if log_row >= 0:
                    self._check(t, warn, chunk[row], qvel)
                    row += 1
                    if stop:
                        raise KeyboardInterrupt
                    if row == CHUNK_SAMPLES:
                        self._flush(chunk, row, samples, sinks)
                        row = 0
                if progress is not None and k % report_every == 0:
                    progress(k / nsteps, t)
        except (SimulationDiverged, KeyboardInterrupt) as err:
            error = err
        finally:
            for sig, handler in handlers.items():
                signal.signal(sig, handler)
        wall = time.perf_counter() - wall0
        if math.isnan(body_x_win[1]):
            body_x_win[1] = float(np.mean(hip_x0 + qpos[body_dofs]))
        self._flush(chunk, row, samples, sinks)
        data = np.concatenate(samples) if samples else np.zeros((0, len(columns)))
        result = SimResult(scn, columns, data)
        if error is None:
            if progress is not None:
                progress(1.0, nsteps * h)
            result.metrics = compute_metrics(
                scn, acc, steps=nsteps, wall_s=wall, window=(t0_win, t1_win),
                window_steps=win_steps, body_x=tuple(body_x_win),
            )  # fmt: skip
        for s in sinks:
            s.close(result.metrics if error is None else None)
        if error is not None:
            if isinstance(error, SimulationDiverged):
                error.result = result
                error.steps_done = k
            raise error
        return result

    @staticmethod
    def _flush(chunk, rows, samples, sinks):
        if rows:
            block = chunk[:rows].copy()
            samples.append(block)
            for s in sinks:
                s.write(block)

    def _check(self, t, warn, last_row, qvel):
        """Raise SimulationDiverged on NaN, a MuJoCo warning or a foot sunk into the soil."""
        for w in (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQVEL,
                  mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADCTRL):  # fmt: skip
            if warn[int(w)].number:
                raise SimulationDiverged(
                    t, f"MuJoCo warning {w.name} (non-finite or huge state); try a smaller "
                    "simulation.dt_s or check the gains and soil parameters")  # fmt: skip
        if not (np.isfinite(last_row).all() and np.isfinite(qvel).all()):
            raise SimulationDiverged(t, "non-finite state; try a smaller simulation.dt_s")
        n = self.scenario.robot.legs
        first = kernel.LEG_COLUMNS.index("heel_depth")
        legs = last_row[1 : 1 + n * kernel.NLEGCOL].reshape(n, kernel.NLEGCOL)
        depths = legs[:, first : first + 2]
        if depths.max() > MAX_DEPTH_M:
            raise SimulationDiverged(
                t, f"a foot is {depths.max():.3f} m deep in the soil (limit {MAX_DEPTH_M} m): "
                "the soil cannot carry the robot; check ground parameters and dt")  # fmt: skip


def simulate(scenario: Scenario | None = None, sinks: list[Sink] = (), progress=None) -> SimResult:
    """Run one scenario (default: the paper's motor-ankle hexapod) and return the result."""
    return Simulation(scenario if scenario is not None else Scenario()).run(sinks, progress)
