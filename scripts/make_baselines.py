"""Regenerate the regression baselines of the project's CI (tests/baselines/*.json).

Run after an intended change of the model's results, and say why in the commit:

    python scripts/make_baselines.py
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: The short runs the CI gate repeats: (scenario file, overrides).
BASELINES = {
    "paper_motor_ankle_short": ("scenarios/paper_motor_ankle.yaml", []),
    "paper_passive_ankle_short": ("scenarios/paper_passive_ankle.yaml", []),
}
SHORT = ["simulation.duration_s=1.2"]  # default numerics (adaptive step), one cycle + 0.2 s


def main() -> int:
    from hexapod.runner import UNCOMPARED
    from hexapod.scenario import load_scenario
    from hexapod.sim import simulate

    for name, (path, extra) in BASELINES.items():
        scn = load_scenario(ROOT / path, [*SHORT, *extra])
        metrics = {k: v for k, v in simulate(scn).metrics.items() if k not in UNCOMPARED}
        baseline = {
            "about": f"hexapod run {path} " + " ".join(f"--set {o}" for o in SHORT + extra),
            **metrics,
        }
        out = ROOT / "tests" / "baselines" / f"{name}.json"
        out.write_text(json.dumps(baseline, indent=2) + "\n")
        print(f"wrote {out.relative_to(ROOT)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
