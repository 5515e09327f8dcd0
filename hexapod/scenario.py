"""Scenario: the typed, validated description of one simulation run.

A scenario is a tree of sections (robot, locomotion, ground, control, ankle, simulation,
output). Every field has a unit in its name or description and a default taken from the
paper's Tables 1 and 2 (:mod:`hexapod.params`), so the empty scenario is the paper's hexapod
with motor-driven ankle walking on compact clay.

Inputs: a YAML file, a mapping, and ``section.key=value`` overrides.
Output: a frozen :class:`Scenario`; errors are collected into one :class:`ScenarioError`
that lists each problem with its dotted path, the value and what is allowed.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from hexapod import params
from hexapod.planner.gaits import GAITS

GaitName = Literal[GAITS]  # the gait names of hexapod.planner.gaits


class ScenarioError(ValueError):
    """A scenario was refused. ``problems`` lists ``(dotted_path, value, message)``."""

    def __init__(self, problems: list[tuple[str, Any, str]], source: str | None = None):
        self.problems = problems
        self.source = source
        head = f"invalid scenario{f' {source}' if source else ''}"
        lines = [f"  {path}: {msg} (got {value!r})" for path, value, msg in problems]
        super().__init__(head + ":\n" + "\n".join(lines))


class _Inconsistent(ValueError):
    """Cross-field problems of a scenario, each (dotted path, value, message)."""

    def __init__(self, problems: list[tuple[str, Any, str]]):
        self.problems = problems
        super().__init__("; ".join(f"{p}: {m}" for p, _, m in problems))


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)


_R = params.TABLE1_ROBOT
_L = params.TABLE1_LOCOMOTION


class Robot(_Section):
    """Robot geometry, masses and body compliance (Table 1, robot model parameters)."""

    legs: int = Field(6, ge=4, description="number of legs n (even); one body segment per leg")
    stroke_pitch_m: float = Field(_R["stroke_pitch_m"], gt=0, description="S_P: pair spacing [m]")
    thigh_length_m: float = Field(_R["thigh_length_m"], gt=0, description="L_i1 [m]")
    shank_length_m: float = Field(_R["shank_length_m"], gt=0, description="L_i2 [m]")
    foot_length_m: float = Field(_R["foot_length_m"], gt=0, description="L_i3, heel to toe [m]")
    foot_offset_m: float = Field(_R["foot_offset_m"], description="O_i: foot path offset [m]")
    body_mass_kg: float = Field(_R["body_mass_kg"], gt=0, description="M_b, split in n [kg]")
    thigh_mass_kg: float = Field(_R["thigh_mass_kg"], gt=0, description="M_i1 [kg]")
    shank_mass_kg: float = Field(_R["shank_mass_kg"], gt=0, description="M_i2 [kg]")
    foot_mass_kg: float = Field(_R["foot_mass_kg"], gt=0, description="M_i3 [kg]")
    body_stiffness_x_N_m: float = Field(_R["body_stiffness_x_N_m"], ge=0, description="K_xH")
    body_stiffness_z_N_m: float = Field(_R["body_stiffness_z_N_m"], ge=0, description="K_yH")
    body_damping_x_Ns_m: float = Field(_R["body_damping_x_Ns_m"], ge=0, description="B_xH")
    body_damping_z_Ns_m: float = Field(_R["body_damping_z_Ns_m"], ge=0, description="B_yH")
    lateral_offset_m: float = Field(0.3, ge=0, description="drawing offset of left/right legs [m]")
    gravity_m_s2: float = Field(params.GRAVITY_M_S2, gt=0, description="gravity [m/s^2]")

    @field_validator("legs")
    @classmethod
    def _even_legs(cls, legs: int) -> int:
        if legs % 2:
            raise ValueError("legs must be even (left/right pairs)")
        return legs

    @property
    def total_mass_kg(self) -> float:
        leg = self.thigh_mass_kg + self.shank_mass_kg + self.foot_mass_kg
        return self.body_mass_kg + self.legs * leg

    @property
    def weight_N(self) -> float:
        return self.total_mass_kg * self.gravity_m_s2


class Locomotion(_Section):
    """Gait and motion plan (Table 1, locomotion parameters)."""

    gait: GaitName = Field("wave", description="periodic gait of the paper (Song & Waldron)")
    phases: tuple[float, ...] | None = Field(
        None, description="explicit phase vector phi_i in [0, 1), one per leg; overrides gait"
    )
    duty_factor: float = Field(_L["duty_factor"], gt=0, lt=1, description="beta, in (0, 1)")
    step_length_m: float = Field(_L["step_length_m"], gt=0, description="L_S [m]")
    body_height_m: float = Field(_L["body_height_m"], gt=0, description="H_B [m]")
    foot_clearance_m: float = Field(_L["foot_clearance_m"], ge=0, description="F_C [m]")
    speed_m_s: float = Field(_L["speed_m_s"], gt=0, description="V_F; cycle T = L_S / V_F [m/s]")
    foot_angle_rad: float = Field(
        0.0,
        gt=-math.pi / 2,
        lt=math.pi / 2,
        description="theta_i3hd: <0 toe-tip, 0 flat foot, >0 heel walking [rad]",
    )

    @property
    def cycle_time_s(self) -> float:
        return self.step_length_m / self.speed_m_s


def _law_field(default: str, builtins: str):
    """A section's ``law``: a built-in by name or a user law (hexapod.laws)."""
    return Field(
        default,
        min_length=1,
        description=f"{builtins}, or a user law 'module:function' or "
        "'path/to/file.py:function' (relative to the scenario file) with the contract of "
        "hexapod.laws",
    )


def _law_params_field(kind: str):
    """A section's ``law_params``: a user law's parameters by the names it declares."""
    return Field(
        default_factory=dict,
        description=f"a user {kind} law's parameters, by the names it declares",
    )


class Ground(_Section):
    """Soil of eq. (10)-(11); ``preset`` gives the defaults, other fields override them."""

    preset: Literal["compact_clay"] = Field("compact_clay", description="Table 1 soil preset")
    stiffness_x_N_m: float | None = Field(None, gt=0, description="K_xF [N/m]")
    stiffness_z_N_m: float | None = Field(None, gt=0, description="K_yF [N/m]")
    damping_x_Ns_m: float | None = Field(None, ge=0, description="B_xF [Ns/m]")
    damping_z_Ns_m: float | None = Field(None, ge=0, description="B_yF [Ns/m]")
    exponent_x: float | None = Field(None, ge=0, description="v_x of eq. (11)")
    exponent_z: float | None = Field(None, ge=0, description="v_y of eq. (11)")
    max_penetration_m: Annotated[float, Field(gt=0)] | Literal["self_consistent"] | None = Field(
        None,
        description="Delta_iyFMax of eq. (11) [m]; default: static penetration of the "
        "standing robot, weight / (2 n K_yF); 'self_consistent': the run's own maximum "
        "penetration, found by fixed-point iteration (hexapod.sim.self_consistent_scenario)",
    )

    law: str = _law_field("paper", "the contact law: 'paper' (eq. 10-11 with the fields above)")
    law_params: dict[str, float] = _law_params_field("contact")

    @field_validator("max_penetration_m", mode="before")
    @classmethod
    def _depth_or_self_consistent(cls, v: Any) -> Any:
        if v is None or v == "self_consistent":
            return v
        try:
            depth = float(v)
        except (TypeError, ValueError):
            depth = math.nan
        if isinstance(v, bool) or not depth > 0 or math.isinf(depth):
            raise ValueError("must be a depth > 0 [m], 'self_consistent' or null (the default)")
        return depth

    def value(self, name: str) -> float:
        own = getattr(self, name)
        return float(own if own is not None else params.SOIL_PRESETS[self.preset][name])


class ForceSensor(_Section):
    """The foot-force sensor of the cascade's inner loop: a first-order low-pass filter."""

    time_constant_s: float = Field(
        1e-3,
        ge=0,
        le=0.1,
        description="T_s of T_s dF_s/dt = F_RF - F_s [s], one sensor per foot feeding all of "
        "its leg's motor joints; 0: an ideal, instantaneous sensor (not converged at "
        "touchdown, docs/model.md). Default 1 ms: a 160 Hz bandwidth",
    )


class Control(_Section):
    """Joint control: cascade Gc2 (Gc1 e - J_F^T F_RF) or plain PD Gc1 e (Table 2, eq. 12)."""

    law: str = _law_field(
        "cascade",
        "the joint control law: 'cascade' (Gc2 (Gc1 e - J_F^T F_RF), Fig. 5), 'pd' (Gc1 e only)",
    )
    law_params: dict[str, float] = _law_params_field("control")
    kp: tuple[float, float, float] = Field(
        params.TABLE2_ACTIVE["kp"], description="Kp_j hip, knee, ankle [Nm/rad]"
    )
    kd: tuple[float, float, float] = Field(
        params.TABLE2_ACTIVE["kd"], description="Kd_j hip, knee, ankle [Nms/rad]"
    )
    force_gain: float = Field(params.FORCE_LOOP_GAIN, gt=0, description="Gc2 (Kp = 0.9)")
    torque_max_Nm: float = Field(params.TORQUE_MAX_NM, gt=0, description="tau_max of eq. (7)")
    force_sensor: ForceSensor = ForceSensor()


class Ankle(_Section):
    """Ankle (j = 3): motor under the controller, or passive spring-dashpot of eq. (8)."""

    mode: Literal["motor", "passive"] = Field("motor", description="motor or passive")
    stiffness_Nm_rad: float = Field(
        params.TABLE2_PASSIVE["K3_Nm_rad"], ge=0, description="K_3 of eq. (8) [Nm/rad]"
    )
    damping_Nms_rad: float = Field(
        params.TABLE2_PASSIVE["B3_Nms_rad"], ge=0, description="B_3 of eq. (8) [Nms/rad]"
    )
    spring_rest_rad: float | None = Field(
        None,
        ge=-3.2,
        le=3.2,
        description="passive ankle: null pulls toward the planned ankle angle theta_i3d(t) "
        "as eq. (8) is written; a number is a fixed rest angle of the ankle joint [rad] "
        "(a plain torsion spring, another reading of the paper)",
    )


class Simulation(_Section):
    """Time integration and the analysis window."""

    duration_s: float = Field(4.0, gt=0, description="simulated time [s]")
    dt_s: float = Field(
        2.5e-6,
        ge=1e-8,
        le=1e-3,
        description="physics timestep [s]: the fine step around contact events when "
        "dt_coarse_s is set, else the fixed step. The default keeps both paper cases within "
        "the convergence tolerances of a 5e-7 s fixed-step reference (docs/bench.md)",
    )
    dt_coarse_s: float | None = Field(
        5e-4,
        gt=0,
        le=1e-3,
        description="step [s] away from contact events, rounded down to a whole multiple of "
        "dt_s; null (or <= dt_s): a fixed step of dt_s. dt_s is then the fine step taken "
        "around touchdown (hexapod.plant.loop)",
    )
    step_growth: float = Field(
        0.02,
        ge=0,
        le=1.0,
        description="after a touchdown the step may grow from dt_s by this much per second "
        "since the latest touchdown [s/s], up to dt_coarse_s (the impact transient); "
        "0: no such limit",
    )
    approach_fraction: float = Field(
        0.5,
        ge=0,
        le=1.0,
        description="a heel or toe above the ground may descend at most this fraction of its "
        "height within one step (at its present rate and acceleration, approach_accel_m_s2 "
        "added), so steps shrink geometrically toward a touchdown; 0: no such limit",
    )
    approach_accel_m_s2: float = Field(
        1000.0,
        ge=0,
        le=1e6,
        description="the downward acceleration [m/s^2] a point above the ground is assumed "
        "able to gain within a step, on top of its measured one (approach_fraction)",
    )
    touchdown_lead_s: float = Field(
        5e-4, ge=0, description="fine steps start this long before a predicted touchdown [s]"
    )
    contact_settle_s: float = Field(
        0.0, ge=0, description="fine steps go on this long after a contact change [s]"
    )
    skip_cycles: int = Field(
        1, ge=0, description="gait cycles left out of the metrics (start transient)"
    )
    seed: int = Field(0, ge=0, description="random seed (the model is deterministic)")
    loop: Literal["compiled", "python"] = Field(
        "compiled",
        description="the step loop: 'compiled' (numba, user laws compiled as C callbacks) or "
        "'python' (the same loop and laws as plain Python: slow, for prototyping laws)",
    )


class Output(_Section):
    """What a run writes."""

    rate_hz: float = Field(1000.0, gt=0, description="timeseries sample rate [Hz]")
    scene_rate_hz: float = Field(
        100.0, gt=0,
        description="sample rate of the 3D scene in the recordings [Hz] (plots and channels "
        "use rate_hz); must divide rate_hz",
    )  # fmt: skip
    rerun: bool = Field(True, description="write run.rrd (Rerun viewer) with `hexapod run`")
    mcap: bool = Field(True, description="write run.mcap (Foxglove, Lichtblick) with `hexapod run`")


class Scenario(_Section):
    """One run of the model. The defaults are the paper's motor-ankle case."""

    name: str = Field("paper_motor_ankle", min_length=1, description="label of the run")
    robot: Robot = Robot()
    locomotion: Locomotion = Locomotion()
    ground: Ground = Ground()
    control: Control = Control()
    ankle: Ankle = Ankle()
    simulation: Simulation = Simulation()
    output: Output = Output()

    @model_validator(mode="after")
    def _consistent(self) -> Scenario:
        problems = []
        loc = self.locomotion
        if loc.phases is not None:
            if len(loc.phases) != self.robot.legs:
                msg = f"needs {self.robot.legs} values, one per leg (robot.legs)"
                problems.append(("locomotion.phases", list(loc.phases), msg))
            bad = [p for p in loc.phases if not 0.0 <= p < 1.0]
            if bad:
                problems.append(("locomotion.phases", bad, "phases must lie in [0, 1)"))
        sim = self.simulation
        per_sample = 1.0 / (self.output.rate_hz * sim.dt_s)
        if per_sample < 1.0 - 1e-9 or abs(per_sample - round(per_sample)) > 1e-6 * per_sample:
            problems.append(("output.rate_hz", self.output.rate_hz,
                             f"must divide 1 / simulation.dt_s = {1.0 / sim.dt_s:g} Hz "
                             "(a whole number of physics steps per sample)"))  # fmt: skip
        ratio = self.output.rate_hz / self.output.scene_rate_hz
        if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6 * ratio:
            msg = f"must divide output.rate_hz = {self.output.rate_hz:g} Hz"
            problems.append(("output.scene_rate_hz", self.output.scene_rate_hz, msg))
        if sim.duration_s < sim.dt_s:
            problems.append(("simulation.duration_s", sim.duration_s,
                             f"must be at least one timestep ({sim.dt_s:g} s)"))  # fmt: skip
        problems += _law_problems(self)
        if problems:
            raise _Inconsistent(problems)
        return self

    # Derived values used across blocks -------------------------------------------------
    @property
    def steps(self) -> int:
        return int(round(self.simulation.duration_s / self.simulation.dt_s))

    @property
    def coarse_ticks(self) -> int:
        """The coarse step in base steps dt_s, rounded down (1: a fixed step of dt_s)."""
        sim = self.simulation
        if sim.dt_coarse_s is None:
            return 1
        return max(1, math.floor(sim.dt_coarse_s / sim.dt_s + 1e-9))

    @property
    def steps_per_sample(self) -> int:
        return int(round(1.0 / (self.output.rate_hz * self.simulation.dt_s)))

    @property
    def max_penetration_m(self) -> float:
        """Delta_iyFMax of eq. (11): scenario value or the static standing penetration.

        'self_consistent' has no value of its own: :class:`hexapod.sim.Simulation` resolves it
        (:func:`hexapod.sim.self_consistent_scenario`) into a scenario with a number; here it
        is the iteration's start, the static value."""
        if isinstance(self.ground.max_penetration_m, float):
            return self.ground.max_penetration_m
        return self.static_max_penetration_m

    @property
    def static_max_penetration_m(self) -> float:
        """W / (2 n K_yF): the static penetration of the robot standing on all 2n points."""
        return self.robot.weight_N / (2 * self.robot.legs * self.ground.value("stiffness_z_N_m"))

    def to_dict(self) -> dict[str, Any]:
        return self.model_dump(mode="json")

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False)


def _law_problems(scn: Scenario) -> list[tuple[str, Any, str]]:
    """A user law that cannot be imported, breaks the contract or gets the wrong parameters;
    parameters given to a built-in law."""
    from hexapod import laws

    out = []
    for section, kind, builtins in (("control", "control", laws.BUILTIN_CONTROL),
                                    ("ground", "contact", laws.BUILTIN_CONTACT)):  # fmt: skip
        sec = getattr(scn, section)
        if sec.law in builtins:
            if sec.law_params:
                out.append((f"{section}.law_params", sec.law_params,
                            f"the built-in law {sec.law!r} takes its parameters from the "
                            "section's own fields; law_params is for user laws"))  # fmt: skip
            continue
        try:
            law = laws.resolve(sec.law, kind)
            laws.law_vector(law, sec.law_params)
        except laws.LawError as err:
            allowed = ", ".join(repr(b) for b in builtins)
            where = "law_params" if "parameters" in str(err) else "law"
            msg = str(err) if where == "law_params" else f"{err} (built-ins: {allowed})"
            out.append((f"{section}.{where}", sec.law if where == "law" else sec.law_params, msg))
    return out


def _anchor_laws(data: dict[str, Any], folder: Path) -> None:
    """Make a relative ``file.py:function`` law reference absolute, relative to ``folder``
    (the scenario file that names it), so that it resolves from any working directory."""
    for section in ("control", "ground"):
        sec = data.get(section)
        ref = sec.get("law") if isinstance(sec, dict) else None
        if isinstance(ref, str) and ":" in ref:
            file, _, attr = ref.rpartition(":")
            if file.endswith(".py") and not Path(file).is_absolute():
                sec["law"] = f"{(folder / file).resolve()}:{attr}"


def _problems(err: ValidationError) -> list[tuple[str, Any, str]]:
    out = []
    for e in err.errors():
        inner = e.get("ctx", {}).get("error")
        if isinstance(inner, _Inconsistent):
            out += inner.problems
            continue
        path = ".".join(str(p) for p in e["loc"]) or "(scenario)"
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            msg = "unknown key"
        out.append((path, e.get("input"), msg))
    return out


def _set_dotted(tree: dict, dotted: str, value: Any) -> None:
    keys = dotted.split(".")
    node = tree
    for k in keys[:-1]:
        node = node.setdefault(k, {})
        if not isinstance(node, dict):
            raise ScenarioError([(dotted, value, f"'{k}' is not a section")])
    node[keys[-1]] = value


def parse_override(text: str) -> tuple[str, Any]:
    """Parse ``section.key=value`` (the value is read as YAML: numbers, lists, strings)."""
    if "=" not in text:
        raise ScenarioError([(text, text, "an override must look like section.key=value")])
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key:
        raise ScenarioError([(text, text, "an override must look like section.key=value")])
    try:
        value = yaml.safe_load(raw)
    except yaml.YAMLError:
        value = raw
    return key, value


def _merge(base: dict, over: dict) -> dict:
    """Deep merge: sections merge key by key, other values of ``over`` replace."""
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def scenario_from_dict(
    data: dict[str, Any] | None,
    overrides: list[str] = (),
    source: str | None = None,
    check_plan: bool = False,
) -> Scenario:
    """Build a validated scenario from a mapping and ``section.key=value`` overrides.

    Every problem found (override syntax, unknown keys, types, ranges, inconsistent
    combinations; with ``check_plan`` also a planned pose out of reach) is reported at
    once in one :class:`ScenarioError`.
    """
    tree = _merge({}, dict(data or {}))
    problems: list[tuple[str, Any, str]] = []
    for item in overrides:
        try:
            key, value = parse_override(item)
            _set_dotted(tree, key, value)
        except ScenarioError as err:
            problems += err.problems
    try:
        scenario = Scenario.model_validate(tree)
    except ValidationError as err:
        raise ScenarioError(problems + _problems(err), source) from None
    if check_plan and not problems:
        problems += plan_problems(scenario)
    if problems:
        raise ScenarioError(problems, source)
    return scenario


def plan_problems(scenario: Scenario) -> list[tuple[str, Any, str]]:
    """The motion plan's problems (a pose out of reach), checked without MuJoCo."""
    from hexapod.planner import MotionPlan, PlanError
    from hexapod.plant.model import hip_layout

    rob = scenario.robot
    layout = hip_layout(rob.legs, rob.stroke_pitch_m, rob.lateral_offset_m)
    try:
        MotionPlan.from_scenario(scenario, layout[:, 0]).check_reach()
    except PlanError as err:
        loc = scenario.locomotion
        return [("locomotion", {"body_height_m": loc.body_height_m,
                                "step_length_m": loc.step_length_m}, str(err))]  # fmt: skip
    return []


def read_scenario_tree(path: str | Path, _seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """The mapping of a scenario file with its ``base:`` chain merged in (base first).

    ``base`` is a path relative to the file that names it; a child's values override its
    base's, section by section.
    """
    path = Path(path)
    if not path.is_file():
        raise ScenarioError([("base" if _seen else "file", str(path), "no such scenario file")])
    if path.resolve() in _seen:
        raise ScenarioError([("base", str(path), "circular base: a file inherits from itself")])
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as err:
        raise ScenarioError([("file", str(path), f"not valid YAML: {err}")]) from None
    if not isinstance(data, dict):
        raise ScenarioError([("file", str(path), "a scenario must be a mapping of sections")])
    _anchor_laws(data, path.parent)
    base = data.pop("base", None)
    if base is None:
        return data
    if not isinstance(base, str):
        raise ScenarioError([("base", base, "must be the path of another scenario file")])
    parent = read_scenario_tree(path.parent / base, (*_seen, path.resolve()))
    parent.pop("name", None)
    return _merge(parent, data)


def load_scenario(
    path: str | Path | None = None, overrides: list[str] = (), check_plan: bool = False
) -> Scenario:
    """Read a scenario YAML file (None: the paper's default) and apply overrides.

    The file may name a ``base:`` scenario to inherit from. Without a ``name`` the
    scenario is named after the file.
    """
    if path is None:
        return scenario_from_dict({}, overrides, "(default)", check_plan)
    data = read_scenario_tree(path)
    data.setdefault("name", Path(path).stem)
    return scenario_from_dict(data, overrides, str(path), check_plan)


def json_schema() -> dict[str, Any]:
    """JSON Schema of the scenario file format (for editors), ``base`` included."""
    schema = Scenario.model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "hexapod scenario"
    schema["properties"]["base"] = {
        "type": "string",
        "description": "path of a scenario file to inherit from (relative to this file)",
    }
    return schema


def paper_scenarios() -> list[Scenario]:
    """The paper's two cases (Section 5.2): motor-driven ankle, passive ankle (Table 2).

    ``scenarios/paper_motor_ankle.yaml`` and ``scenarios/paper_passive_ankle.yaml`` spell
    the same scenarios out (a test checks it).
    """
    return [
        scenario_from_dict({"name": "paper_motor_ankle"}),
        scenario_from_dict({"name": "paper_passive_ankle", "ankle": {"mode": "passive"}}),
    ]
