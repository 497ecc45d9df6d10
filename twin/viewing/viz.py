"""Run folders as rerun recordings: the rig in 3D, the controller and IMU traces, two runs side by side.

Every rerun call of the project is in this module (docs/design.md: its API moves).
Import it only when a recording is asked for: ``import rerun`` alone costs
about 0.25 s.

Entity paths, one subtree per run under its label (``twin``, ``hardware``, or
``twin_a`` / ``twin_b`` for two runs of one source)::

    /LABEL/rig                                   the rig's world frame R (z up); pairs: placed side by side
    /LABEL/rig/label                             pairs: the run's name above its rig
    /LABEL/rig/stand/GEOM                        static geoms of the stand (MJCF geom names)
    /LABEL/rig/stand/rotor                       the hinge: Transform3D over time from the trace's
                                                 true angle (hardware: the encoder's)
    /LABEL/rig/stand/rotor/GEOM                  the rotor bell, index mark
    /LABEL/rig/stand/rotor/mount/GEOM            the bracket
    /LABEL/rig/stand/rotor/imu_board/GEOM        the board, the chip, its x marking
    /LABEL/rig/stand/rotor/imu_board/imu         site `imu`: arrows along the sensor axes x, y, z of S
    /LABEL/rig/stand/rotor/counterweight/GEOM    the brass counterweight
    /LABEL/controller/angle_rad/{reference,target,encoder,true}
    /LABEL/controller/error_rad/{controller,tracking}
    /LABEL/controller/{command,step_index,slip_s}
    /LABEL/imu/gyro_rad_s/{x,y,z}/{measured,true,saturated}
    /LABEL/imu/accel_m_s2/{x,y,z}/{measured,true,saturated}
    /difference/controller/..., /difference/imu/...   second run minus first (pairs only), on the
                                                 first run's times, for the signals both runs have

All series are on the timeline ``profile_time`` (duration since the start of
the profile, twin.runfolder.rundata). A series that a run lacks (a hardware run has no
true angle and no ground truth; an unsaturated IMU has no saturated samples)
is simply not logged, so its view stays empty. Bulk data goes through
``send_columns``; ``log`` is used only for static things (geoms, styles).
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import subprocess
import sys
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from twin.rig import plant
from twin.runfolder import rundata
from twin.errors import InputError
from twin.sensor.rotation import quat_to_mat

APP_ID = "twin"
TIMELINE = "profile_time"
DIFFERENCE = "difference"
AXIS_NAMES = ("x", "y", "z")
# Where the two rigs of a pair stand, so that both rotors are seen in one 3D
# view: 18 cm apart along world x, clear of the 10 cm base plates. The camera
# looks from +y, so the first run, at +x, is on the left.
PAIR_OFFSETS_M = ((0.09, 0.0, 0.0), (-0.09, 0.0, 0.0))
IMU_AXIS_LENGTH_M = 0.015  # 15 mm arrows on a 25 mm board

# Tab10 colours: the first run in cool hues, the second in warm ones, so an
# overlay of the same signal from both tells them apart.
FAMILIES = (
    ((31, 119, 180), (44, 160, 44), (148, 103, 189), (23, 190, 207), (127, 127, 127)),
    ((255, 127, 14), (214, 39, 40), (140, 86, 75), (188, 189, 34), (227, 119, 194)),
)
# Differences in greys and dark hues, apart from both runs' colours.
DIFFERENCE_FAMILY = ((40, 40, 40), (150, 150, 150), (100, 70, 170), (0, 128, 128), (100, 100, 100))
SATURATED_COLOR = (230, 0, 0)
# The colour slot of each signal in its run's family.
SLOTS = {"reference": 4, "target": 2, "encoder": 0, "true": 1, "controller": 0, "tracking": 1,
         "command": 0, "step_index": 0, "slip_s": 2, "x": 0, "y": 1, "z": 2}


@dataclasses.dataclass(frozen=True)
class Series:
    """One scalar time series of a run.

    Parameters
    ----------
    path : str
        Entity path below the run's label, e.g. ``controller/angle_rad/encoder``.
    time_s : np.ndarray
        Times on the profile clock.
    values : np.ndarray
        Values; non-finite samples are left out when logged.
    name : str
        Legend name, without the run's label.
    slot : int
        Colour slot in the run's family.
    points : bool
        Markers instead of a line (saturated samples).
    faint : bool
        A thin, light line (the true IMU signals under the measured ones).
    """

    path: str
    time_s: np.ndarray
    values: np.ndarray
    name: str
    slot: int = 0
    points: bool = False
    faint: bool = False


def run_series(run: rundata.RunData, gravity_R_m_s2: np.ndarray) -> list[Series]:
    """Every scalar series of a run under its entity path (see the module docstring).

    Parameters
    ----------
    run : twin.runfolder.rundata.RunData
        The run, on the profile clock.
    gravity_R_m_s2 : np.ndarray, shape (3,)
        Gravity in the world frame, for the true specific force.

    Returns
    -------
    list of Series
        Including the all-NaN ones (a hardware run's true angle); the logger
        skips those.
    """
    tr = run.trace
    t = tr["time_s"]
    out = [Series(f"controller/angle_rad/{role}", t, tr[column], role, SLOTS[role])
           for role, column in (("reference", "reference_rad"), ("target", "target_rad"),
                                ("encoder", "encoder_rad"), ("true", "angle_rad"))]
    out += [
        Series("controller/error_rad/controller", t, rundata.controller_error_rad(tr), "error: target - encoder", SLOTS["controller"]),
        Series("controller/error_rad/tracking", t, rundata.tracking_error_rad(tr), "error: true - reference", SLOTS["tracking"]),
        Series("controller/command", t, tr["command"], "command mc", SLOTS["command"]),
        Series("controller/step_index", t, tr["step_index"], "step index", SLOTS["step_index"]),
    ]
    if run.step_period_s is not None:
        out.append(Series("controller/slip_s", t, rundata.slip_s(t, tr["step_index"], run.step_period_s), "slip", SLOTS["slip_s"]))
    if run.imu is not None:
        imu = run.imu
        for sensor, values, column in (("gyro_rad_s", imu.gyro_rad_s, 0), ("accel_m_s2", imu.accel_m_s2, 3)):
            for i, ax in enumerate(AXIS_NAMES):
                short = sensor.split("_")[0]  # the unit is in the view's title
                out.append(Series(f"imu/{sensor}/{ax}/measured", imu.time_s, values[:, i], f"{short} {ax}", SLOTS[ax]))
                if imu.saturated is not None:
                    sat = imu.saturated[:, column + i]
                    out.append(Series(f"imu/{sensor}/{ax}/saturated", imu.time_s[sat], values[sat, i], f"{short} {ax} saturated", points=True))
    if run.groundtruth is not None:
        gyro_true, accel_true = rundata.true_imu(run.groundtruth, gravity_R_m_s2)
        for sensor, values in (("gyro_rad_s", gyro_true), ("accel_m_s2", accel_true)):
            for i, ax in enumerate(AXIS_NAMES):
                out.append(Series(f"imu/{sensor}/{ax}/true", run.groundtruth.time_s, values[:, i], f"{sensor.split('_')[0]} {ax} true", SLOTS[ax], faint=True))
    return out


# Signals whose difference (second run minus first) a pair shows.
DIFFERENCE_PATHS = (
    "controller/angle_rad/encoder", "controller/angle_rad/true",
    "controller/error_rad/controller", "controller/error_rad/tracking",
    "controller/command", "controller/slip_s",
    *(f"imu/{s}/{ax}/{kind}" for s in ("gyro_rad_s", "accel_m_s2") for ax in AXIS_NAMES for kind in ("measured", "true")),
)


def difference_series(first: list[Series], second: list[Series]) -> list[Series]:
    """second - first for each of DIFFERENCE_PATHS that both runs have, on the first run's times.

    Parameters
    ----------
    first, second : list of Series
        :func:`run_series` of the two runs, on one clock.

    Returns
    -------
    list of Series
        Paths as in the runs; NaN where the second run does not cover a time.
    """
    a = {s.path: s for s in first}
    b = {s.path: s for s in second}
    out = []
    for path in DIFFERENCE_PATHS:
        if path in a and path in b and np.isfinite(a[path].values).any() and np.isfinite(b[path].values).any():
            sa, sb = a[path], b[path]
            out.append(dataclasses.replace(sa, values=rundata.resample(sb.time_s, sb.values, sa.time_s) - sa.values))
    return out


# ---- the 3D rig -----------------------------------------------------------------------


def rig_model(run: rundata.RunData) -> mujoco.MjModel:
    """The MuJoCo model of a run's rig: its axis, with its own mount if meta.json records one.

    Parameters
    ----------
    run : twin.runfolder.rundata.RunData
        The run.

    Returns
    -------
    mujoco.MjModel
        From :func:`twin.rig.plant.build_model`; hardware runs get the shipped mount.
    """
    mount = None
    recorded = (run.meta.get("params") or {}).get("mount")
    if isinstance(recorded, dict):
        with contextlib.suppress(TypeError, ValueError):
            mount = plant.MountParams(imu_offset_m=tuple(recorded["imu_offset_m"]), board_mass_kg=float(recorded["board_mass_kg"]))
    try:
        return plant.build_model(run.axis, mount=mount)
    except (KeyError, InputError):
        return plant.build_model(run.axis)


def _body_paths(model: mujoco.MjModel) -> list[str]:
    """Entity path of each body below the rig: the kinematic tree (world = '')."""
    paths = [""]
    for b in range(1, model.nbody):
        parent = paths[model.body_parentid[b]]
        paths.append(f"{parent}/{model.body(b).name or f'body_{b}'}".lstrip("/"))
    return paths


def _xyzw(q_wxyz) -> list[float]:
    w, x, y, z = (float(v) for v in q_wxyz)
    return [x, y, z, w]


def _geom_archetype(model: mujoco.MjModel, g: int):
    """The rerun shape of geom g at its own origin, or None for what is not drawn (planes, heightfields)."""
    size = model.geom_size[g]
    mat = model.geom_matid[g]
    rgba = model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g]
    color = [np.clip(np.round(np.asarray(rgba) * 255), 0, 255).astype(np.uint8)]
    kind = model.geom_type[g]
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return rr.Boxes3D(half_sizes=[size], colors=color, fill_mode="solid")
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:  # MuJoCo: radius, half-length along z; rerun: centred along z
        return rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], colors=color, fill_mode="solid")
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:  # rerun's capsule runs from 0 to +length
        return rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]], translations=[[0, 0, -size[1]]], colors=color, fill_mode="solid")
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=color, fill_mode="solid")
    if kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        return rr.Ellipsoids3D(half_sizes=[size], colors=color, fill_mode="solid")
    if kind == mujoco.mjtGeom.mjGEOM_MESH:
        m = model.geom_dataid[g]
        v0, nv = model.mesh_vertadr[m], model.mesh_vertnum[m]
        f0, nf = model.mesh_faceadr[m], model.mesh_facenum[m]
        return rr.Mesh3D(vertex_positions=model.mesh_vert[v0:v0 + nv], triangle_indices=model.mesh_face[f0:f0 + nf], albedo_factor=color[0])
    return None


def _hinge_poses(model: mujoco.MjModel, body: int, joint: int, angle_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The hinge body's pose in its parent over time: translations (N, 3) and quaternions (N, 4, xyzw).

    x_parent = p_b + R_b (a + R(n, q) (x - a)) for anchor a and axis n in the
    body frame, so the translation is p_b + R_b (a - R(n, q) a).
    """
    p_b = np.asarray(model.body_pos[body], float)
    q_b = np.asarray(model.body_quat[body], float)
    anchor = np.asarray(model.jnt_pos[joint], float)
    n = np.asarray(model.jnt_axis[joint], float) / np.linalg.norm(model.jnt_axis[joint])
    half = 0.5 * angle_rad
    q_hinge = np.column_stack([np.cos(half), np.sin(half)[:, None] * n])  # wxyz
    q = rundata.quat_mul(np.broadcast_to(q_b, q_hinge.shape), q_hinge)
    rot_b = quat_to_mat(q_b[None])[0]
    rot_hinge = quat_to_mat(q_hinge)
    translation = p_b + (anchor - rot_hinge @ anchor) @ rot_b.T
    return translation, q[:, [1, 2, 3, 0]]


def log_rig(rec: rr.RecordingStream, root: str, model: mujoco.MjModel, time_s: np.ndarray, angle_rad: np.ndarray,
            offset_m=(0.0, 0.0, 0.0), label: str | None = None) -> None:
    """The rig's geoms, its IMU axes and the rotor's motion under ``root``.

    Parameters
    ----------
    rec : rerun.RecordingStream
        Where to log.
    root : str
        Entity path of the rig's world frame, e.g. ``/twin/rig``.
    model : mujoco.MjModel
        The compiled rig (bodies, geoms, the hinge, site ``imu``).
    time_s, angle_rad : np.ndarray
        The hinge angle over time (rows with a NaN angle are left out).
    offset_m : sequence of 3 floats
        Where the rig stands in the recording's space (pairs: side by side).
    label : str, optional
        A text label above the rig.
    """
    rec.log(root, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log(root, rr.Transform3D(translation=list(offset_m)), static=True)
    if label:
        rec.log(f"{root}/label", rr.Points3D([[0.0, 0.0, 0.16]], radii=[0.0005], labels=[label], show_labels=True), static=True)
    paths = _body_paths(model)
    hinge_joint = {int(model.jnt_bodyid[j]): j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE}
    for b in range(1, model.nbody):
        path = f"{root}/{paths[b]}"
        if b in hinge_joint:
            keep = np.isfinite(angle_rad)
            translation, quaternion = _hinge_poses(model, b, hinge_joint[b], angle_rad[keep])
            rec.send_columns(path, indexes=[_time_column(time_s[keep])],
                             columns=rr.Transform3D.columns(translation=translation, quaternion=quaternion))
        else:
            rec.log(path, rr.Transform3D(translation=model.body_pos[b], quaternion=rr.Quaternion(xyzw=_xyzw(model.body_quat[b]))), static=True)
    children = {b: set() for b in range(model.nbody)}
    for b in range(1, model.nbody):
        children[int(model.body_parentid[b])].add(paths[b].rsplit("/", 1)[-1])
    for g in range(model.ngeom):
        shape = _geom_archetype(model, g)
        if shape is None:
            continue
        name = model.geom(g).name or f"geom_{g}"
        if name in children[int(model.geom_bodyid[g])]:  # a geom named like a child body would share its entity
            name += "_geom"
        path = f"{root}/{paths[model.geom_bodyid[g]]}/{name}".replace("//", "/")
        rec.log(path, rr.Transform3D(translation=model.geom_pos[g], quaternion=rr.Quaternion(xyzw=_xyzw(model.geom_quat[g]))), static=True)
        rec.log(path, shape, static=True)
    for s in range(model.nsite):
        path = f"{root}/{paths[model.site_bodyid[s]]}/{model.site(s).name or f'site_{s}'}".replace("//", "/")
        rec.log(path, rr.Transform3D(translation=model.site_pos[s], quaternion=rr.Quaternion(xyzw=_xyzw(model.site_quat[s]))), static=True)
        rec.log(path, rr.Arrows3D(vectors=np.eye(3) * IMU_AXIS_LENGTH_M, colors=[(230, 40, 40), (40, 180, 40), (40, 80, 230)],
                                  labels=["x", "y", "z"], radii=0.0004), static=True)


# ---- recording ------------------------------------------------------------------------


def _time_column(time_s: np.ndarray) -> rr.TimeColumn:
    """The profile_time index in whole nanoseconds, rounded: rerun's own float conversion truncates
    (4.103 s would become 4102999999 ns, off the run folder's 1 ms grid)."""
    return rr.TimeColumn(TIMELINE, duration=np.rint(np.asarray(time_s) * 1e9).astype("timedelta64[ns]"))


def _log_series(rec: rr.RecordingStream, root: str, series: Series, color, label: str) -> bool:
    """One series through send_columns, with its static style; False (nothing logged) when it has no data."""
    keep = np.isfinite(series.values) & np.isfinite(series.time_s)
    if not keep.any():
        return False
    path = f"{root}/{series.path}"
    name = f"{label}: {series.name}"
    if series.points:
        rec.log(path, rr.SeriesPoints(colors=[SATURATED_COLOR], markers=["cross"], marker_sizes=[4.0], names=[name]), static=True)
    elif series.faint:
        light = tuple(int(c + 0.55 * (255 - c)) for c in color)
        rec.log(path, rr.SeriesLines(colors=[light], widths=[1.0], names=[name]), static=True)
    else:
        rec.log(path, rr.SeriesLines(colors=[color], widths=[1.5], names=[name]), static=True)
    rec.send_columns(path, indexes=[_time_column(series.time_s[keep])],
                     columns=rr.Scalars.columns(scalars=series.values[keep]))
    return True


def default_labels(runs: Sequence[rundata.RunData]) -> list[str]:
    """Entity roots for the runs: their sources, made unique (``twin_a``, ``twin_b``).

    Parameters
    ----------
    runs : sequence of twin.runfolder.rundata.RunData
        One or two runs.

    Returns
    -------
    list of str
        One label per run.
    """
    labels = [_entity_name(r.source) for r in runs]
    if len(set(labels)) < len(labels):
        labels = [f"{lab}_{chr(ord('a') + i)}" for i, lab in enumerate(labels)]
    return labels


def _entity_name(text: str) -> str:
    name = "".join(c if c.isalnum() or c in "_-" else "_" for c in text) or "run"
    return name if name != DIFFERENCE else f"{name}_run"


def check_labels(labels: Sequence[str], n_runs: int) -> list[str]:
    """Validate user labels: one per run, distinct, usable as entity names.

    Parameters
    ----------
    labels : sequence of str
        From ``--labels``.
    n_runs : int
        How many runs.

    Returns
    -------
    list of str
        The labels.

    Raises
    ------
    InputError
        Wrong count, duplicates, or characters other than letters, digits, '_' and '-'.
    """
    labels = list(labels)
    if len(labels) != n_runs:
        raise InputError(f"--labels needs {n_runs} name(s), got {len(labels)}")
    for lab in labels:
        if not lab or lab == DIFFERENCE or _entity_name(lab) != lab:
            raise InputError(f"--labels: {lab!r} is not usable as an entity name (letters, digits, '_', '-'; not '{DIFFERENCE}')")
    if len(set(labels)) != len(labels):
        raise InputError("--labels must differ")
    return labels


def log_runs(rec: rr.RecordingStream, runs: Sequence[rundata.RunData], labels: Sequence[str],
             offsets_s: Sequence[float] | None = None) -> dict[str, int]:
    """Log one run, or a pair with its differences, into a recording.

    Parameters
    ----------
    rec : rerun.RecordingStream
        The recording (with its sink set).
    runs : sequence of twin.runfolder.rundata.RunData
        One or two runs of one axis.
    labels : sequence of str
        Entity root of each run.
    offsets_s : sequence of float, optional
        Added to each run's profile clock (the comparison's alignment); zero
        by default: both start their profile at 0 s.

    Returns
    -------
    dict of str to int
        Samples logged per entity path (what the tests check against).
    """
    rundata.check_same_axis(list(runs))
    offsets_s = list(offsets_s) if offsets_s is not None else [0.0] * len(runs)
    counts: dict[str, int] = {}
    all_series = []
    for i, (run, label, offset) in enumerate(zip(runs, labels, offsets_s)):
        model = rig_model(run)
        series = [dataclasses.replace(s, time_s=s.time_s + offset) for s in run_series(run, np.asarray(model.opt.gravity))]
        all_series.append(series)
        family = FAMILIES[i % len(FAMILIES)]
        for s in series:
            if _log_series(rec, f"/{label}", s, family[s.slot % len(family)], label):
                counts[f"/{label}/{s.path}"] = int(np.count_nonzero(np.isfinite(s.values) & np.isfinite(s.time_s)))
        placement = PAIR_OFFSETS_M[i] if len(runs) == 2 else (0.0, 0.0, 0.0)
        log_rig(rec, f"/{label}/rig", model, run.trace["time_s"] + offset, rundata.rotor_angle_rad(run.trace),
                offset_m=placement, label=label if len(runs) == 2 else None)
    if len(runs) == 2:
        for s in difference_series(all_series[0], all_series[1]):
            color = DIFFERENCE_FAMILY[s.slot % len(DIFFERENCE_FAMILY)]
            if _log_series(rec, f"/{DIFFERENCE}", s, color, f"{labels[1]} - {labels[0]}"):
                counts[f"/{DIFFERENCE}/{s.path}"] = int(np.count_nonzero(np.isfinite(s.values)))
    return counts


# ---- blueprints -----------------------------------------------------------------------


def _eye(pair: bool) -> rrb.EyeControls3D:
    # From the motor's side (+y, where the bracket and board are; the upright
    # at -y would hide them), a little to the right and above, looking at the
    # motor axis 100 mm up: the hinge axis points at the viewer, so the
    # rotor's pitch or roll is seen in the image plane.
    if pair:
        return rrb.EyeControls3D(position=[0.15, 0.42, 0.24], look_target=[0.0, 0.02, 0.08], eye_up=[0, 0, 1])
    return rrb.EyeControls3D(position=[0.12, 0.32, 0.20], look_target=[0.0, 0.02, 0.08], eye_up=[0, 0, 1])


def single_blueprint(label: str) -> rrb.Blueprint:
    """Blueprint of one run: the rig in 3D, the controller traces, the IMU traces.

    Parameters
    ----------
    label : str
        The run's entity root.

    Returns
    -------
    rerun.blueprint.Blueprint
    """
    r = f"/{label}"
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin=f"{r}/rig", name=f"{label}: rig", eye_controls=_eye(False)),
            rrb.Vertical(
                rrb.TimeSeriesView(origin=f"{r}/controller/angle_rad", name="angle [rad]"),
                rrb.TimeSeriesView(origin=f"{r}/controller/error_rad", name="error [rad]"),
                rrb.TimeSeriesView(origin=f"{r}/controller/command", name="command mc"),
                rrb.Horizontal(rrb.TimeSeriesView(origin=f"{r}/controller/step_index", name="step index"),
                               rrb.TimeSeriesView(origin=f"{r}/controller/slip_s", name="slip [s]")),
                name="controller",
            ),
            rrb.Vertical(
                *(rrb.TimeSeriesView(origin=f"{r}/imu/gyro_rad_s/{ax}", name=f"gyro {ax} [rad/s]") for ax in AXIS_NAMES),
                *(rrb.TimeSeriesView(origin=f"{r}/imu/accel_m_s2/{ax}", name=f"accel {ax} [m/s²]") for ax in AXIS_NAMES),
                name="IMU",
            ),
            column_shares=[2, 3, 3],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE),
    )


def _four(a: str, b: str, tail: str, title: str, overlay: Sequence[str] | None = None) -> list[rrb.TimeSeriesView]:
    """A row of four views of one signal group: first run, second run, both overlaid, their difference."""
    overlay = list(overlay) if overlay is not None else [f"/{a}/{tail}/**", f"/{b}/{tail}/**"]
    return [
        rrb.TimeSeriesView(origin=f"/{a}/{tail}", name=f"{a}: {title}"),
        rrb.TimeSeriesView(origin=f"/{b}/{tail}", name=f"{b}: {title}"),
        rrb.TimeSeriesView(origin="/", contents=overlay, name=f"both: {title}"),
        rrb.TimeSeriesView(origin=f"/{DIFFERENCE}/{tail}", name=f"difference: {title}"),
    ]


def pair_blueprint(a: str, b: str) -> rrb.Blueprint:
    """Blueprint of two runs: both rotors in 3D; each run's traces, their overlay and difference.

    Each tab is a grid whose columns are: the first run, the second run, the
    same signal from both overlaid, and second minus first.

    Parameters
    ----------
    a, b : str
        Entity roots of the first and second run.

    Returns
    -------
    rerun.blueprint.Blueprint
    """
    enc = "controller/angle_rad/encoder"
    tracking = rrb.Grid(
        *_four(a, b, "controller/angle_rad", "angle [rad]", overlay=[f"/{a}/{enc}", f"/{b}/{enc}", f"/{a}/controller/angle_rad/reference"]),
        *_four(a, b, "controller/error_rad", "error [rad]",
               overlay=[f"/{a}/controller/error_rad/controller", f"/{b}/controller/error_rad/controller"]),
        grid_columns=4, name="tracking")
    controller = rrb.Grid(
        *_four(a, b, "controller/command", "command mc"),
        *_four(a, b, "controller/slip_s", "slip [s]"),
        rrb.TimeSeriesView(origin=f"/{a}/controller/step_index", name=f"{a}: step index"),
        rrb.TimeSeriesView(origin=f"/{b}/controller/step_index", name=f"{b}: step index"),
        rrb.TimeSeriesView(origin="/", contents=[f"/{a}/controller/step_index", f"/{b}/controller/step_index"], name="both: step index"),
        grid_columns=4, name="controller")
    imu = rrb.Grid(
        *(v for sensor, unit in (("gyro_rad_s", "rad/s"), ("accel_m_s2", "m/s²"))
          for v in _four(a, b, f"imu/{sensor}", f"{sensor.split('_')[0]} [{unit}]",
                         overlay=[f"/{r}/imu/{sensor}/{ax}/measured" for r in (a, b) for ax in AXIS_NAMES])),
        grid_columns=4, name="IMU")
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="/", contents=[f"/{a}/rig/**", f"/{b}/rig/**"], name=f"rotors: {a} (left), {b} (right)",
                              eye_controls=_eye(True)),
            rrb.Tabs(tracking, controller, imu, active_tab=0),
            column_shares=[1.4, 3],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE),
    )


def blueprint_for(labels: Sequence[str]) -> rrb.Blueprint:
    """The single-run or the pair blueprint, by the number of labels."""
    return pair_blueprint(*labels) if len(labels) == 2 else single_blueprint(labels[0])


# ---- sinks: file, native viewer, web viewer -------------------------------------------


def _recording(name: str) -> rr.RecordingStream:
    rec = rr.RecordingStream(APP_ID)
    rec.send_recording_name(name)
    return rec


def write_rrd(path: str | Path, runs: Sequence[rundata.RunData], labels: Sequence[str], offsets_s=None) -> dict[str, int]:
    """Write the recording to an .rrd file, atomically (a temporary sibling renamed when complete).

    Parameters
    ----------
    path : str or Path
        The .rrd file; missing folders are made (``--rrd RUN/run.rrd``
        names a folder that twin.run is about to write).
    runs, labels, offsets_s
        As in :func:`log_runs`.

    Returns
    -------
    dict of str to int
        Samples per entity path.

    Raises
    ------
    InputError
        The folder cannot be made.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InputError(f"{path}: cannot make folder {path.parent} ({e.strerror or e})") from None
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    # mkstemp makes the file 0600; give it the mode a plain open() would.
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    try:
        rec = _recording(" vs ".join(labels))
        rec.save(tmp, default_blueprint=blueprint_for(labels))
        counts = log_runs(rec, runs, labels, offsets_s)
        rec.flush(timeout_sec=60.0)
        rec.disconnect()  # closes the file and writes its footer
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return counts


def spawn(runs: Sequence[rundata.RunData], labels: Sequence[str], offsets_s=None) -> None:
    """Open the native viewer (a detached process) and stream the recording to it.

    Parameters
    ----------
    runs, labels, offsets_s
        As in :func:`log_runs`.
    """
    rec = _recording(" vs ".join(labels))
    rec.spawn(default_blueprint=blueprint_for(labels))
    log_runs(rec, runs, labels, offsets_s)
    rec.flush(timeout_sec=60.0)
    rec.disconnect()


def viewer_binary() -> str:
    """The rerun CLI shipped in the rerun-sdk wheel (package rerun_cli), else `rerun` on PATH."""
    try:
        import rerun_cli

        exe = Path(rerun_cli.__file__).with_name("rerun")
        if exe.is_file():
            return str(exe)
    except ImportError:
        pass
    import shutil

    found = shutil.which("rerun")
    if found is None:
        raise InputError("the rerun viewer binary is not installed (pip install rerun-sdk)")
    return found


def web_url(web_port: int, grpc_port: int) -> str:
    """The address that opens the web viewer on the served recording (127.0.0.1: the gRPC side is IPv4 only)."""
    return f"http://127.0.0.1:{web_port}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc_port}%2Fproxy"


def _die_with_parent() -> None:
    """In the viewer's child process (Linux): end it when this process ends, even when killed
    without a chance to clean up (SIGTERM, SIGKILL), so no server is left holding the ports."""
    if sys.platform.startswith("linux"):
        import ctypes
        import signal

        PR_SET_PDEATHSIG = 1  # linux/prctl.h
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


@contextlib.contextmanager
def served(rrd_path: str | Path, web_port: int = 9090, grpc_port: int = 9876) -> Iterator[subprocess.Popen]:
    """Serve an .rrd file with the web viewer on 127.0.0.1 only, for the life of the context.

    The SDK's own serve_grpc / serve_web_viewer listen on every interface;
    the CLI takes ``--bind``, so the recording is served by the CLI from a
    file. The viewer process is ended by its PID on exit.

    Parameters
    ----------
    rrd_path : str or Path
        The recording.
    web_port, grpc_port : int
        Ports of the web viewer (HTTP) and of the gRPC data server.

    Yields
    ------
    subprocess.Popen
        The viewer server process.
    """
    cmd = [viewer_binary(), "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(web_port),
           "--port", str(grpc_port), str(rrd_path)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, preexec_fn=_die_with_parent)
    try:
        yield proc
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def serve(runs: Sequence[rundata.RunData], labels: Sequence[str], offsets_s=None, web_port: int = 9090,
          grpc_port: int = 9876) -> None:
    """Serve the recording to the web viewer on 127.0.0.1 until Ctrl-C.

    Parameters
    ----------
    runs, labels, offsets_s
        As in :func:`log_runs`.
    web_port, grpc_port : int
        Ports of the web viewer and of the gRPC data server.
    """
    with tempfile.TemporaryDirectory(prefix="twin-serve-") as tmp:
        rrd = Path(tmp) / "recording.rrd"
        write_rrd(rrd, runs, labels, offsets_s)
        with served(rrd, web_port, grpc_port) as proc:
            print(f"serving the web viewer at {web_url(web_port, grpc_port)}  (Ctrl-C to stop)", file=sys.stderr, flush=True)
            try:
                rc = proc.wait()
            except KeyboardInterrupt:
                return
            if rc:
                raise InputError(f"the rerun web viewer exited with status {rc} (ports {web_port}/{grpc_port} in use?)")
