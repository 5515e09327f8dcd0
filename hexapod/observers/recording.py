"""Recordings a researcher opens: Rerun (``run.rrd``) and MCAP (``run.mcap``).

Both are observers of the timeseries (:class:`hexapod.sim.Sink`): they receive the same
rows as ``timeseries.csv`` (same samples, same SI units; time is simulated time) chunk by
chunk while the run goes, and write them at once, so an interrupted or diverged run leaves
a recording that opens and holds everything up to that moment.

Geometry is rebuilt from the logged columns: hip (hip_x, hip_z), knee from the thigh angle
q1 and the thigh length, heel and toe from their logged positions; each leg is drawn at its
lateral offset (``robot.lateral_offset_m``, drawing only: the model is planar).

- Rerun: a 3D scene on the ``sim_time`` timeline (z up): ground, body segments, legs, heel
  and toe points coloured by contact, ground-reaction arrows, the planned toe paths and the
  traces of hips, knees and toes; time series per joint (planned vs actual angle; applied
  vs commanded torque with +-tau_max), per foot (heel/toe forces and penetration), per hip
  (planned vs actual x, z), the gait diagram and the power; a text panel with the scenario
  and, at the end, the metrics; a default blueprint. Everything is sent in columns, one
  ``send_columns`` per entity and chunk.
- MCAP (written with the Foxglove SDK, Foxglove's own writer, so that the well-known
  schemas are exactly what Foxglove and Lichtblick expect): ``/tf`` ``foxglove.FrameTransforms``
  (hip, thigh, shank and foot frames of every leg), ``/robot`` ``foxglove.SceneUpdate`` (the
  links and segments, once, attached to their frames), ``/contacts`` ``foxglove.SceneUpdate``
  (heel/toe markers and force arrows), and JSON-schema channels ``/joints``, ``/torques``,
  ``/contact_forces``, ``/hips``, ``/power`` with one field per leg and joint (e.g.
  ``/joints.L1.hip.q``), ``/scenario`` and ``/metrics``. Log time = simulated time [ns].
  Chunked, zstd-compressed.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from hexapod.plant.model import SEGMENT_HALF_SIZE, hip_layout

JOINTS = ("hip", "knee", "ankle")
ARROW_M_PER_N = 1e-3  # ground-reaction arrow length per newton [m/N]
PUSH_RGBA = (40, 200, 80, 255)
FREE_RGBA = (150, 150, 150, 255)
LEG_COLORS = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
)


class _Geometry:
    """Column indices and the per-row 3D geometry of the robot (vectorised over rows)."""

    def __init__(self, columns, scenario):
        rob = scenario.robot
        self.n = rob.legs
        self.l1 = rob.thigh_length_m
        self.y = hip_layout(rob.legs, rob.stroke_pitch_m, rob.lateral_offset_m)[:, 1]
        pos = {c: k for k, c in enumerate(columns)}
        self.col = lambda name: np.array([pos[f"L{i + 1}.{name}"] for i in range(self.n)])
        self.power = pos["power_W"]
        out = scenario.output
        self.scene_stride = int(round(out.rate_hz / out.scene_rate_hz))
        self.sample = 0  # index of the next row's sample

    def scene_rows(self, rows):
        """The rows of the 3D scene (every ``scene_stride``-th sample), then advance."""
        k = self.sample + np.arange(rows.shape[0])
        self.sample += rows.shape[0]
        return rows[k % self.scene_stride == 0]

    def points(self, rows):
        """hip, knee, heel, toe: arrays (rows, n, 3)."""
        c = self.col
        r = rows.shape[0]
        y = np.broadcast_to(self.y, (r, self.n))
        hip = np.stack([rows[:, c("hip_x")], y, rows[:, c("hip_z")]], axis=-1)
        q1 = rows[:, c("q1")]
        knee = hip + self.l1 * np.stack([np.sin(q1), np.zeros_like(q1), -np.cos(q1)], axis=-1)
        heel = np.stack([rows[:, c("heel_x")], y, rows[:, c("heel_z")]], axis=-1)
        toe = np.stack([rows[:, c("toe_x")], y, rows[:, c("toe_z")]], axis=-1)
        return hip, knee, heel, toe

    def contacts(self, rows):
        """Contact points (rows, 2n, 3), forces (rows, 2n, 3), pushing flags (rows, 2n)."""
        c = self.col
        _, _, heel, toe = self.points(rows)
        pts = np.stack([heel, toe], axis=2).reshape(rows.shape[0], 2 * self.n, 3)
        zeros = np.zeros((rows.shape[0], self.n))
        f_heel = np.stack([rows[:, c("heel_fx")], zeros, rows[:, c("heel_fz")]], axis=-1)
        f_toe = np.stack([rows[:, c("toe_fx")], zeros, rows[:, c("toe_fz")]], axis=-1)
        forces = np.stack([f_heel, f_toe], axis=2).reshape(rows.shape[0], 2 * self.n, 3)
        push = np.stack([rows[:, c("heel_contact")], rows[:, c("toe_contact")]], axis=2)
        return pts, forces, push.reshape(rows.shape[0], 2 * self.n) > 0.5


def _planned_toe_paths(scenario, rate_hz: float) -> np.ndarray:
    from hexapod.planner import PLAN_FIELDS, MotionPlan

    rob = scenario.robot
    layout = hip_layout(rob.legs, rob.stroke_pitch_m, rob.lateral_offset_m)
    plan = MotionPlan.from_scenario(scenario, layout[:, 0])
    times = np.arange(0.0, scenario.simulation.duration_s, 1.0 / min(rate_hz, 200.0))
    p = plan.over(times)
    x, z = p[:, :, PLAN_FIELDS.index("toe_x")], p[:, :, PLAN_FIELDS.index("toe_z")]
    y = np.broadcast_to(layout[:, 1], x.shape)
    return np.stack([x, y, z], axis=-1).transpose(1, 0, 2)  # (n, samples, 3)


def scenario_markdown(scenario) -> str:
    t = scenario.locomotion.cycle_time_s
    return (
        f"# {scenario.name}\n\nSilva, Machado & Jesus (2006) model; SI units. Cycle "
        f"T = {t:g} s.\n\n```yaml\n{scenario.to_yaml()}```\n"
    )


def metrics_markdown(metrics) -> str:
    if not metrics:
        return "# Metrics\n\nThe run did not finish (diverged or interrupted).\n"
    return f"# Metrics\n\n```json\n{json.dumps(metrics, indent=2)}\n```\n"


# ----------------------------------------------------------------------------- Rerun


def blueprint(legs: int):
    """The default layout: 3D scene left; plots in tabs right; parameters and metrics."""
    import rerun.blueprint as rrb

    def per_leg(kind, title):
        return rrb.Grid(
            *[
                rrb.TimeSeriesView(origin=f"/plots/{kind}/L{i + 1}", name=f"L{i + 1} {title}")
                for i in range(legs)
            ],
            name=title,
        )

    scene = rrb.Spatial3DView(
        origin="/world", name="robot", contents=["+ /world/**", "- /world/traces/**"]
    )
    traces = rrb.Spatial3DView(
        origin="/world",
        name="traces of hips, knees and toes (Fig. 4)",
        contents=["+ /world/ground", "+ /world/planned_toe_paths", "+ /world/traces/**"],
        time_ranges=[
            rrb.VisibleTimeRange(
                "sim_time",
                start=rrb.TimeRangeBoundary.infinite(),
                end=rrb.TimeRangeBoundary.cursor_relative(),
            )
        ],
    )
    plots = rrb.Tabs(
        per_leg("joints", "joint angles"),
        per_leg("torques", "joint torques"),
        per_leg("feet", "foot forces and penetration"),
        per_leg("hips", "hip path"),
        rrb.Vertical(
            rrb.TimeSeriesView(origin="/plots/gait", name="gait diagram"),
            rrb.TimeSeriesView(origin="/plots/power", name="power"),
            name="gait, power",
        ),
        rrb.Horizontal(
            rrb.TextDocumentView(origin="/info/scenario", name="scenario"),
            rrb.TextDocumentView(origin="/info/metrics", name="metrics"),
            name="info",
        ),
    )
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Vertical(scene, traces), plots, column_shares=[2, 3]),
        rrb.TimePanel(state="expanded"),
        collapse_panels=False,
    )


class RerunSink:
    """Streams the run to ``path`` (.rrd) for the Rerun viewer."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.rec = None

    def start(self, columns, scenario) -> None:
        import rerun as rr

        self.rr = rr
        self.g = _Geometry(columns, scenario)
        self.tmax = scenario.control.torque_max_Nm
        n = self.g.n
        rec = rr.RecordingStream("hexapod", recording_id=f"{scenario.name}")
        rec.save(str(self.path), default_blueprint=blueprint(n))
        self.rec = rec
        paths = _planned_toe_paths(scenario, scenario.output.rate_hz)
        x0, x1 = paths[:, :, 0].min() - 1.0, paths[:, :, 0].max() + 1.0
        rec.log(
            "/world/ground",
            rr.Boxes3D(
                centers=[[(x0 + x1) / 2, 0, -0.005]],
                half_sizes=[[(x1 - x0) / 2, 1.0, 0.005]],
                colors=[[150, 120, 90]],
                fill_mode="solid",
            ),
            static=True,
        )
        rec.log(
            "/world/planned_toe_paths",
            rr.LineStrips3D(paths, colors=[[90, 90, 200]], radii=0.003),
            static=True,
        )
        rec.log(
            "/world/robot/segments",
            rr.Boxes3D(half_sizes=[SEGMENT_HALF_SIZE] * n, colors=[[170, 170, 180]]),
            static=True,
        )
        leg_colors = [LEG_COLORS[i % len(LEG_COLORS)] for i in range(n)]
        rec.log(
            "/world/robot/legs",
            rr.LineStrips3D([[[0, 0, 0]]] * n, colors=leg_colors, radii=0.015),
            static=True,
        )
        rec.log("/world/robot/contacts", rr.Points3D([[0, 0, 0]], radii=0.02), static=True)
        rec.log(
            "/world/robot/ground_forces",
            rr.Arrows3D(origins=[[0, 0, 0]], vectors=[[0, 0, 0]], colors=[[220, 60, 60]]),
            static=True,
        )
        for part, color in (
            ("hips", (200, 200, 200)),
            ("knees", (120, 160, 220)),
            ("toes", (80, 200, 120)),
        ):
            rec.log(
                f"/world/traces/{part}",
                rr.Points3D([[0, 0, 0]], colors=[color], radii=0.004),
                static=True,
            )
        series = rr.SeriesLines
        for i in range(n):
            p = f"/plots/%s/L{i + 1}"
            for j in JOINTS:
                rec.log(
                    p % "joints" + f"/{j}",
                    series(
                        names=[f"L{i + 1} {j} actual [rad]", f"L{i + 1} {j} planned [rad]"],
                        colors=[[31, 119, 180], [255, 127, 14]],
                        widths=[1.5, 1.0],
                    ),
                    static=True,
                )
                rec.log(
                    p % "torques" + f"/{j}",
                    series(
                        names=[
                            f"L{i + 1} {j} applied [Nm]",
                            f"L{i + 1} {j} commanded [Nm]",
                            "+tau_max",
                            "-tau_max",
                        ],
                        colors=[[31, 119, 180], [255, 127, 14], [0, 0, 0], [0, 0, 0]],
                        widths=[1.5, 1.0, 0.5, 0.5],
                    ),
                    static=True,
                )
            for q, unit in (("fz", "N"), ("fx", "N"), ("depth", "m")):
                rec.log(
                    p % "feet" + f"/{q}",
                    series(
                        names=[f"L{i + 1} heel {q} [{unit}]", f"L{i + 1} toe {q} [{unit}]"],
                        colors=[[214, 39, 40], [44, 160, 44]],
                    ),
                    static=True,
                )
            for axis in ("x", "z"):
                rec.log(
                    p % "hips" + f"/{axis}",
                    series(
                        names=[
                            f"L{i + 1} hip {axis} actual [m]",
                            f"L{i + 1} hip {axis} planned [m]",
                        ],
                        colors=[[31, 119, 180], [255, 127, 14]],
                    ),
                    static=True,
                )
        rec.log(
            "/plots/gait",
            series(names=[f"L{i + 1} support" for i in range(n)], colors=leg_colors),
            static=True,
        )
        rec.log("/plots/power", series(names=["sum |tau qdot| [W]"]), static=True)
        rec.log(
            "/info/scenario",
            rr.TextDocument(scenario_markdown(scenario), media_type="text/markdown"),
            static=True,
        )
        rec.log(
            "/info/metrics",
            rr.TextDocument(metrics_markdown(None), media_type="text/markdown"),
            static=True,
        )

    def write(self, rows: np.ndarray) -> None:
        rr, rec, g = self.rr, self.rec, self.g
        n, r = g.n, rows.shape[0]
        send = rec.send_columns
        scene = g.scene_rows(rows)
        if scene.shape[0]:
            self._scene(scene)
        idx = [rr.TimeColumn("sim_time", duration=rows[:, 0])]
        c = g.col
        scalars = rr.Scalars.columns
        lim = np.full(r, self.tmax)
        for i in range(n):
            for k, j in enumerate(JOINTS):
                q = np.stack([rows[:, c(f"q{k + 1}")[i]], rows[:, c(f"q{k + 1}_des")[i]]], 1)
                send(f"/plots/joints/L{i + 1}/{j}", idx, scalars(scalars=q))
                t = np.stack(
                    [rows[:, c(f"tau{k + 1}")[i]], rows[:, c(f"tau{k + 1}_cmd")[i]], lim, -lim], 1
                )
                send(f"/plots/torques/L{i + 1}/{j}", idx, scalars(scalars=t))
            for q in ("fz", "fx", "depth"):
                name = "_depth" if q == "depth" else f"_{q}"
                v = np.stack([rows[:, c("heel" + name)[i]], rows[:, c("toe" + name)[i]]], 1)
                send(f"/plots/feet/L{i + 1}/{q}", idx, scalars(scalars=v))
            for axis in ("x", "z"):
                v = np.stack([rows[:, c(f"hip_{axis}")[i]], rows[:, c(f"hip_{axis}_des")[i]]], 1)
                send(f"/plots/hips/L{i + 1}/{axis}", idx, scalars(scalars=v))
        contact = np.maximum(rows[:, c("heel_contact")], rows[:, c("toe_contact")])
        gait = (n - np.arange(n))[None, :] + 0.8 * contact  # leg 1 on top, bar = support
        send("/plots/gait", idx, scalars(scalars=gait))
        send("/plots/power", idx, scalars(scalars=rows[:, g.power]))

    def _scene(self, rows: np.ndarray) -> None:
        rr, g = self.rr, self.g
        n, r = g.n, rows.shape[0]
        send = self.rec.send_columns
        idx = [rr.TimeColumn("sim_time", duration=rows[:, 0])]
        hip, knee, heel, toe = g.points(rows)
        legs = np.stack([hip, knee, heel, toe], axis=2).reshape(r * n, 4, 3)
        send("/world/robot/legs", idx, rr.LineStrips3D.columns(strips=legs).partition([n] * r))
        segments = rr.Boxes3D.columns(centers=hip.reshape(-1, 3))
        send("/world/robot/segments", idx, segments.partition([n] * r))
        pts, forces, push = g.contacts(rows)
        colors = np.where(push.reshape(-1, 1), PUSH_RGBA, FREE_RGBA).astype(np.uint8)
        contacts = rr.Points3D.columns(positions=pts.reshape(-1, 3), colors=colors)
        send("/world/robot/contacts", idx, contacts.partition([2 * n] * r))
        arrows = rr.Arrows3D.columns(
            origins=pts.reshape(-1, 3), vectors=ARROW_M_PER_N * forces.reshape(-1, 3)
        )
        send("/world/robot/ground_forces", idx, arrows.partition([2 * n] * r))
        for part, p in (("hips", hip), ("knees", knee), ("toes", toe)):
            points = rr.Points3D.columns(positions=p.reshape(-1, 3))
            send(f"/world/traces/{part}", idx, points.partition([n] * r))

    def close(self, metrics) -> None:
        if self.rec is None:
            return
        self.rec.log(
            "/info/metrics",
            self.rr.TextDocument(metrics_markdown(metrics), media_type="text/markdown"),
            static=True,
        )
        self.rec.flush()
        self.rec.disconnect()
        self.rec = None

    def abort(self) -> None:
        """After an I/O failure: flush what can be flushed, never wait long (a file writer
        that died on a full disk would make a plain flush wait forever)."""
        if self.rec is None:
            return
        rec, self.rec = self.rec, None
        try:
            rec.flush(timeout_sec=2.0)
        except Exception:
            pass


# ------------------------------------------------------------------------------ MCAP


def _quat_about_lateral(angle):
    """Quaternion (x, y, z, w) of a rotation by ``angle`` about (0, -1, 0): the hinge axis."""
    return 0.0, -np.sin(angle / 2.0), 0.0, np.cos(angle / 2.0)


def _json_template(tree) -> tuple[str, list[int]]:
    """JSON text with ``%r`` where each leaf (a column index) goes, and those indices.

    Formatting one row's values into it is far cheaper than building and encoding nested
    dicts per message; ``repr`` of a float is its shortest exact decimal form.
    """
    index: list[int] = []

    def walk(node):
        if isinstance(node, dict):
            return {k: walk(v) for k, v in node.items()}
        index.append(int(node))
        return "@@value@@"

    return json.dumps(walk(tree)).replace('"@@value@@"', "%r"), index


def _json_schema(fields_by_leg: dict[str, list[str]], legs: int, title: str) -> dict:
    group = {
        k: {"type": "object", "properties": {f: {"type": "number"} for f in v}}
        for k, v in fields_by_leg.items()
    }
    leg = {"type": "object", "properties": group}
    props = {f"L{i + 1}": leg for i in range(legs)}
    props["t"] = {"type": "number", "description": "simulated time [s]"}
    return {"title": title, "type": "object", "properties": props}


class McapSink:
    """Streams the run to ``path`` (.mcap) for Foxglove and Lichtblick."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.writer = None

    def start(self, columns, scenario) -> None:
        import foxglove
        from foxglove import channels as ch
        from foxglove import messages as fm
        from foxglove.mcap import MCAPWriteOptions

        self.fm = fm
        self.g = _Geometry(columns, scenario)
        n = self.g.n
        rob = scenario.robot
        self.lengths = (rob.thigh_length_m, rob.shank_length_m, rob.foot_length_m)
        self.ctx = foxglove.Context()
        self.writer = foxglove.open_mcap(
            str(self.path),
            allow_overwrite=True,
            context=self.ctx,
            writer_options=MCAPWriteOptions(chunk_size=1 << 20),
        )
        ctx = self.ctx
        self.tf = ch.FrameTransformsChannel("/tf", context=ctx)
        self.robot = ch.SceneUpdateChannel("/robot", context=ctx)
        self.contact_scene = ch.SceneUpdateChannel("/contacts", context=ctx)

        def json_channel(topic, fields, title):
            schema = foxglove.Schema(
                name=title,
                encoding="jsonschema",
                data=json.dumps(_json_schema(fields, n, title)).encode(),
            )
            return foxglove.Channel(topic, schema=schema, message_encoding="json", context=ctx)

        self.joints = json_channel(
            "/joints", {j: ["q", "q_des"] for j in JOINTS}, "hexapod.JointAngles"
        )
        self.torques = json_channel(
            "/torques", {j: ["tau", "tau_cmd"] for j in JOINTS}, "hexapod.JointTorques"
        )
        self.forces = json_channel(
            "/contact_forces",
            {p: ["fx", "fz", "contact", "depth"] for p in ("heel", "toe")},
            "hexapod.ContactForces",
        )
        self.hips = json_channel("/hips", {"hip": ["x", "z", "x_des", "z_des"]}, "hexapod.Hips")

        def named(topic, name, schema):
            data = json.dumps({"title": name, **schema}).encode()
            return foxglove.Channel(
                topic,
                schema=foxglove.Schema(name=name, encoding="jsonschema", data=data),
                message_encoding="json",
                context=ctx,
            )

        number = {"type": "number"}
        power = {"type": "object", "properties": {"t": number, "power_W": number}}
        self.power = named("/power", "hexapod.Power", power)
        self.metrics = named("/metrics", "hexapod.Metrics", {"type": "object"})
        scen = named("/scenario", "hexapod.Scenario", {"type": "object"})
        scen.log(scenario.to_dict(), log_time=0)
        self._log_robot(scenario, n)
        c = self.g.col
        self.cols = {
            name: c(name)
            for name in (
                "hip_x",
                "hip_z",
                "hip_x_des",
                "hip_z_des",
                "q1",
                "q2",
                "q3",
                "q1_des",
                "q2_des",
                "q3_des",
                "tau1",
                "tau2",
                "tau3",
                "tau1_cmd",
                "tau2_cmd",
                "tau3_cmd",
                "heel_fx",
                "heel_fz",
                "toe_fx",
                "toe_fz",
                "heel_contact",
                "toe_contact",
                "heel_depth",
                "toe_depth",
            )
        }
        pos = {name: k for k, name in enumerate(columns)}

        def tree(fields):  # {"t": column, "L1": {group: {field: column}}, ...}
            out = {"t": pos["t"]}
            for i in range(n):
                out[f"L{i + 1}"] = {
                    group: {f: pos[f"L{i + 1}.{col}"] for f, col in items.items()}
                    for group, items in fields.items()
                }
            return out

        joint_fields = {
            j: {"q": f"q{a + 1}", "q_des": f"q{a + 1}_des"} for a, j in enumerate(JOINTS)
        }
        torque_fields = {
            j: {"tau": f"tau{a + 1}", "tau_cmd": f"tau{a + 1}_cmd"} for a, j in enumerate(JOINTS)
        }
        force_fields = {
            p: {"fx": f"{p}_fx", "fz": f"{p}_fz", "contact": f"{p}_contact", "depth": f"{p}_depth"}
            for p in ("heel", "toe")
        }
        hip_fields = {
            "hip": {"x": "hip_x", "z": "hip_z", "x_des": "hip_x_des", "z_des": "hip_z_des"}
        }
        self.json_channels, index = [], []
        for channel, fields in (
            (self.joints, joint_fields),
            (self.torques, torque_fields),
            (self.forces, force_fields),
            (self.hips, hip_fields),
        ):
            template, idx = _json_template(tree(fields))
            self.json_channels.append((channel, template, len(idx)))
            index += idx
        self.json_index = np.array(index)

    def _log_robot(self, scenario, n):
        fm = self.fm
        l1, l2, l3 = self.lengths
        blue = fm.Color(r=0.3, g=0.45, b=0.7, a=1.0)
        grey = fm.Color(r=0.7, g=0.7, b=0.72, a=1.0)

        def line(frame, a, b, eid):
            return fm.SceneEntity(
                frame_id=frame,
                id=eid,
                frame_locked=True,
                lines=[
                    fm.LinePrimitive(
                        type=fm.LinePrimitiveLineType.LineStrip,
                        thickness=0.03,
                        points=[
                            fm.Point3(x=a[0], y=a[1], z=a[2]),
                            fm.Point3(x=b[0], y=b[1], z=b[2]),
                        ],
                        color=blue,
                    )
                ],
            )

        entities = []
        hx, hy, hz = SEGMENT_HALF_SIZE
        for i in range(n):
            p = f"L{i + 1}_"
            entities.append(
                fm.SceneEntity(
                    frame_id=p + "hip",
                    id=p + "segment",
                    frame_locked=True,
                    cubes=[
                        fm.CubePrimitive(size=fm.Vector3(x=2 * hx, y=2 * hy, z=2 * hz), color=grey)
                    ],
                )
            )
            entities.append(line(p + "thigh", (0, 0, 0), (0, 0, -l1), p + "thigh"))
            entities.append(line(p + "shank", (0, 0, 0), (0, 0, -l2), p + "shank"))
            entities.append(line(p + "foot", (0, 0, 0), (l3, 0, 0), p + "foot"))
        self.robot.log(fm.SceneUpdate(entities=entities), log_time=0)

    def write(self, rows: np.ndarray) -> None:
        g = self.g
        scene = (g.sample + np.arange(rows.shape[0])) % g.scene_stride == 0
        g.sample += rows.shape[0]
        pts, forces, push = g.contacts(rows)
        for k in range(rows.shape[0]):
            row = rows[k]
            ns = int(round(float(row[0]) * 1e9))
            if scene[k]:
                self._scene_row(row, ns, pts[k], forces[k], push[k])
            self._log_json(row, ns)
            self.power.log({"t": float(row[0]), "power_W": float(row[g.power])}, log_time=ns)
        self._last_ns = int(round(float(rows[-1, 0]) * 1e9))

    def _scene_row(self, row, ns, pts, forces, push):
        """One sample of the 3D scene: /tf frame transforms and /contacts markers."""
        fm, g, cols = self.fm, self.g, self.cols
        n = g.n
        l1, l2, _ = self.lengths
        zero_q = fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
        stamp = fm.Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)
        v = {name: row[idx] for name, idx in cols.items()}
        transforms = []
        for i in range(n):
            p = f"L{i + 1}_"
            transforms.append(
                fm.FrameTransform(
                    timestamp=stamp,
                    parent_frame_id="world",
                    child_frame_id=p + "hip",
                    translation=fm.Vector3(x=v["hip_x"][i], y=g.y[i], z=v["hip_z"][i]),
                    rotation=zero_q,
                )
            )
            for parent, child, offset, q in (
                ("hip", "thigh", 0.0, v["q1"][i]),
                ("thigh", "shank", -l1, v["q2"][i]),
                ("shank", "foot", -l2, v["q3"][i]),
            ):
                qx, qy, qz, qw = _quat_about_lateral(q)
                transforms.append(
                    fm.FrameTransform(
                        timestamp=stamp,
                        parent_frame_id=p + parent,
                        child_frame_id=p + child,
                        translation=fm.Vector3(x=0.0, y=0.0, z=offset),
                        rotation=fm.Quaternion(x=qx, y=qy, z=qz, w=qw),
                    )
                )
        self.tf.log(fm.FrameTransforms(transforms=transforms), log_time=ns)
        spheres, arrows = [], []
        for m in range(2 * n):
            x, y, z = pts[m]
            on = bool(push[m])
            color = (
                fm.Color(r=0.15, g=0.8, b=0.3, a=1.0)
                if on
                else fm.Color(r=0.6, g=0.6, b=0.6, a=1.0)
            )
            spheres.append(
                fm.SpherePrimitive(
                    pose=fm.Pose(position=fm.Vector3(x=x, y=y, z=z), orientation=zero_q),
                    size=fm.Vector3(x=0.04, y=0.04, z=0.04),
                    color=color,
                )
            )
            fx, _, fz = forces[m]
            mag = float(np.hypot(fx, fz))
            if mag > 0.0:
                ang = float(np.arctan2(fz, fx))  # arrow along +x rotated about -y
                qx, qy, qz, qw = _quat_about_lateral(ang)
                arrows.append(
                    fm.ArrowPrimitive(
                        pose=fm.Pose(
                            position=fm.Vector3(x=x, y=y, z=z),
                            orientation=fm.Quaternion(x=qx, y=qy, z=qz, w=qw),
                        ),
                        shaft_length=ARROW_M_PER_N * mag,
                        shaft_diameter=0.01,
                        head_length=0.03,
                        head_diameter=0.025,
                        color=fm.Color(r=0.86, g=0.24, b=0.24, a=1.0),
                    )
                )
        self.contact_scene.log(
            fm.SceneUpdate(
                entities=[
                    fm.SceneEntity(
                        timestamp=stamp,
                        frame_id="world",
                        id="contacts",
                        spheres=spheres,
                        arrows=arrows,
                    )
                ]
            ),
            log_time=ns,
        )

    def _log_json(self, row, ns):
        values = row[self.json_index].tolist()
        k = 0
        for channel, template, count in self.json_channels:
            channel.log(template % tuple(values[k : k + count]), log_time=ns)
            k += count

    def close(self, metrics) -> None:
        if self.writer is None:
            return
        self.metrics.log(
            json.loads(json.dumps(metrics or {"status": "unfinished"}, default=float)),
            log_time=getattr(self, "_last_ns", 0),
        )
        self.writer.close()
        self.writer = None
