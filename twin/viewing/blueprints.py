"""rerun blueprints: the views of one run, and of two runs side by side with their differences."""

from __future__ import annotations

from collections.abc import Sequence
import rerun.blueprint as rrb
from twin.viewing.entities import AXIS_NAMES, DIFFERENCE, TIMELINE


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
