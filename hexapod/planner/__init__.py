"""Planner block (Fig. 5, left): gait phases -> hip and foot paths -> inverse kinematics.

Input: a :class:`~hexapod.scenario.Scenario` and each hip's nominal x [m] (read back from
the compiled model). Output: per-leg planned Cartesian and joint trajectories at any time
(:meth:`MotionPlan.at`), and a reach check run before any simulation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hexapod.planner.gaits import gait_phases, support_intervals
from hexapod.planner.trajectory import GAIT_PARAMS, NPLAN, PLAN_FIELDS, plan_into, plan_legs

__all__ = [
    "GAIT_PARAMS",
    "NPLAN",
    "PLAN_FIELDS",
    "MotionPlan",
    "PlanError",
    "gait_phases",
    "support_intervals",
]


def _compiled(name: str, dispatcher):
    """The planner's entry point ``name``: from the native object (:mod:`hexapod.native`,
    no numba in the process) or, when it is off, numba's dispatcher."""
    from hexapod import native

    found = native.get()
    if found is None:
        return dispatcher
    return lambda *args: found.call(name, *args)


class PlanError(ValueError):
    """The planned motion cannot be executed (e.g. a pose out of the leg's reach)."""


@dataclass(frozen=True)
class MotionPlan:
    phases: np.ndarray  # (n,) phase phi_i of each leg [-]
    hip_x0: np.ndarray  # (n,) nominal hip x at t = 0 [m]
    gait_params: np.ndarray  # GAIT_PARAMS vector

    @classmethod
    def from_scenario(cls, scenario, hip_x0) -> MotionPlan:
        loc, rob = scenario.locomotion, scenario.robot
        if loc.phases is not None:
            phases = np.asarray(loc.phases, dtype=float)
        else:
            phases = gait_phases(loc.gait, loc.duty_factor, rob.legs)
        values = {
            "cycle_s": loc.cycle_time_s,
            "duty_factor": loc.duty_factor,
            "step_length_m": loc.step_length_m,
            "foot_clearance_m": loc.foot_clearance_m,
            "speed_m_s": loc.speed_m_s,
            "body_height_m": loc.body_height_m,
            "foot_angle_rad": loc.foot_angle_rad,
            "foot_offset_m": rob.foot_offset_m,
            "thigh_m": rob.thigh_length_m,
            "shank_m": rob.shank_length_m,
            "foot_m": rob.foot_length_m,
        }
        gp = np.array([values[k] for k in GAIT_PARAMS], dtype=float)
        # contiguous float arrays: the compiled planner's arguments
        return cls(np.ascontiguousarray(phases, dtype=float),
                   np.ascontiguousarray(hip_x0, dtype=float), gp)  # fmt: skip

    @property
    def cycle_s(self) -> float:
        return float(self.gait_params[GAIT_PARAMS.index("cycle_s")])

    @property
    def duty_factor(self) -> float:
        return float(self.gait_params[GAIT_PARAMS.index("duty_factor")])

    def at(self, t: float) -> np.ndarray:
        """Plan of every leg at time t: array (n_legs, NPLAN), columns PLAN_FIELDS."""
        out = np.empty((self.phases.size, NPLAN))
        _compiled("plan_legs", plan_legs)(float(t), self.phases, self.hip_x0, self.gait_params, out)
        return out

    def over(self, times) -> np.ndarray:
        """Plan at each time: array (len(times), n_legs, NPLAN)."""
        times = np.ascontiguousarray(times, dtype=float)
        out = np.empty((times.size, self.phases.size, NPLAN))
        _compiled("plan_into", plan_into)(times, self.phases, self.hip_x0, self.gait_params, out)
        return out

    def check_reach(self, samples_per_cycle: int = 2000) -> None:
        """Raise :class:`PlanError` if any planned pose of one cycle is out of reach.

        The hip-relative plan is periodic in T, so one cycle sampled finely covers a run.
        """
        times = np.linspace(0.0, self.cycle_s, samples_per_cycle + 1)
        plan = self.over(times)
        excess = plan[:, :, PLAN_FIELDS.index("reach_excess")]
        if np.any(excess > 0.0):
            k, leg = np.unravel_index(np.argmax(excess), excess.shape)
            g = dict(zip(GAIT_PARAMS, self.gait_params, strict=True))
            l1, l2, l3, theta = g["thigh_m"], g["shank_m"], g["foot_m"], g["foot_angle_rad"]
            p = dict(zip(PLAN_FIELDS, plan[k, leg], strict=True))
            # the ankle relative to the hip, as the inverse kinematics sees it (eq. 4b)
            d = float(np.hypot(p["toe_x"] - p["hip_x"] - l3 * np.cos(theta),
                               p["toe_z"] - p["hip_z"] - l3 * np.sin(theta)))  # fmt: skip
            if d > l1 + l2:
                where = (f"reaches {d:.4f} m, {d - (l1 + l2):.4f} m beyond L_i1 + L_i2 = "
                         f"{l1 + l2:.4f} m, the farthest the thigh and shank reach")  # fmt: skip
            else:
                where = (f"falls to {d:.4f} m, {abs(l1 - l2) - d:.4f} m below |L_i1 - L_i2| = "
                         f"{abs(l1 - l2):.4f} m, the nearest the thigh and shank fold")  # fmt: skip
            raise PlanError(
                f"planned pose out of reach: leg {leg + 1} at t = {times[k]:.4f} s "
                f"(and every cycle after): the hip-ankle distance {where}; change "
                "locomotion.body_height_m, step_length_m, duty_factor or the leg lengths"
            )
