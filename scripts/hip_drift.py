"""Where the hip's x drift comes from (docs/model.md, "The robot runs ahead of its plan").

    python scripts/hip_drift.py

For each configuration, the plan's own hip speed, the measured speed, the drift per cycle
(``hip_drift_x_m_per_cycle``) and an exact split of the hip's x error gained over each
whole cycle of each leg (touchdown to next touchdown, planned times, whole cycles after the
first) into: the toe's slip over the stance (the toe's error change: the planned toe
stands still), the change of the hip's position relative to its stance toe against the
plan (the leg's own joints), and the swing (the hip carried by the other legs). Also the
plain and detrended RMS at 4 s and 10 s: the drift, not the tracking, grows the paper's
index.
"""

from __future__ import annotations

import numpy as np

from hexapod.planner import support_intervals
from hexapod.scenario import scenario_from_dict
from hexapod.sim import Simulation, analysis_window

CONFIGS = {
    "motor ankle (default)": [],
    "passive ankle": ["ankle.mode=passive"],
    "motor ankle, instantaneous sensor": ["control.force_sensor.time_constant_s=0"],
    "motor ankle, plain PD (no force loop)": ["control.law=pd"],
    "motor ankle, Delta_max self-consistent": ["ground.max_penetration_m=self_consistent"],
}


def split(res) -> dict[str, float]:
    """Mean over legs and whole cycles of each part of the hip's x error gain [m]."""
    scn, t = res.scenario, res.t
    loc = scn.locomotion
    cycle, beta = loc.cycle_time_s, loc.duty_factor
    phases = Simulation(scn).plan.phases
    t0, _ = analysis_window(scn)
    parts: dict[str, list[float]] = {"slip": [], "leg": [], "swing": [], "touchdown toe": []}
    for i, phase in enumerate(phases):
        p = f"L{i + 1}."
        eh = res[p + "hip.x_m"] - res[p + "hip.x_des_m"]
        et = res[p + "toe.x_m"] - res[p + "toe.x_des_m"]
        for td, lo in support_intervals(float(phase), cycle, beta, float(t[-1])):
            if td < t0 - 1e-9 or td + cycle > t[-1]:
                continue
            a, b, c = np.searchsorted(t, [td, lo, td + cycle])
            parts["slip"].append(et[b] - et[a])
            parts["leg"].append((eh[b] - et[b]) - (eh[a] - et[a]))
            parts["swing"].append(eh[c] - eh[b])
            parts["touchdown toe"].append(et[a])
    return {k: float(np.mean(v)) for k, v in parts.items()}


def main() -> None:
    print(
        "| configuration | plan hip speed [m/s] | speed [m/s] | drift [mm/cycle] | toe slip "
        "in stance | hip vs stance toe | swing | toe error at touchdown [mm] |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for name, extra in CONFIGS.items():
        sim = Simulation(scenario_from_dict({}, extra))
        res = sim.run()
        m, t = res.metrics, res.t
        t0, t1 = analysis_window(res.scenario)
        sel = (t >= t0) & (t < t1)
        plan_speed = np.polyfit(t[sel], res["L1.hip.x_des_m"][sel], 1)[0]
        s = split(res)
        print(f"| {name} | {plan_speed:.4f} | {m['mean_forward_speed_m_s']:.4f} | "
              f"{1e3 * m['hip_drift_x_m_per_cycle']:.2f} | {1e3 * s['slip']:+.2f} | "
              f"{1e3 * s['leg']:+.2f} | {1e3 * s['swing']:+.2f} | "
              f"{1e3 * s['touchdown toe']:+.2f} |")  # fmt: skip
    print()
    print(
        "| configuration | walk [s] | hip x RMS [mm] | drift [mm/cycle] | RMS about the "
        "drift [mm] | E_av [J/m] |"
    )
    print("|---|---|---|---|---|---|")
    for name in ("motor ankle (default)", "passive ankle"):
        for dur in (4.0, 10.0):
            m = (
                Simulation(scenario_from_dict({}, [*CONFIGS[name], f"simulation.duration_s={dur}"]))
                .run()
                .metrics
            )
            print(f"| {name} | {dur:g} | {1e3 * m['hip_error_rms_x_m']:.2f} | "
                  f"{1e3 * m['hip_drift_x_m_per_cycle']:.2f} | "
                  f"{1e3 * m['hip_error_detrended_rms_x_m']:.2f} | "
                  f"{m['energy_per_distance_J_m']:.1f} |")  # fmt: skip


if __name__ == "__main__":
    main()
