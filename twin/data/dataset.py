"""`python -m twin.dataset`: many twin runs for Kalman / particle filter work, with splits.

    python -m twin.dataset --runs 200 --out data/ [--workers 2] [--config FILE] [--csv] [--export mcap]

DIR/
  dataset.json           the configuration and seed (a rerun must match it)
  runs/run_0000/         one run folder each: meta.json and mav0/imu0/sensor.yaml;
                         with --csv also the CSV files of python -m twin.run
  manifest.json          every run's seed, drawn parameters, split, Table III metrics,
                         schedule slip and whether its rig still followed the profile
  imu/split=SPLIT/run_0000.parquet
                         each run's IMU samples (SI and register counts) with ground
                         truth, one row per sample: mav0's three CSV files
  trace/split=SPLIT/run_0000.parquet
                         the loop's trace rows (trace.csv)
  profile/split=SPLIT/run_0000.parquet
                         the 10 ms motion table (profile.csv)
  mcap/run_0000.mcap     with --export mcap: the run as ROS 2 messages (twin.export,
                         docs/exports.md); one flat folder, since a run's split changes
                         when the dataset grows, and not beside the Parquet files, which
                         pyarrow reads as one table only while the folder holds nothing else

The Parquet files hold every number the CSV files would: formatting 14 MB of
CSV per 20 s run is skipped unless --csv asks for it (runs longer than
twin.run's streaming threshold write CSV anyway; their Parquet files are
made from it).

Each run's draws and seed come from SeedSequence([dataset seed, index]), so
the dataset is byte-identical whatever the number of workers, and a rerun
skips the runs already complete (run folders and Parquet files are renamed
into place only when complete, so a killed build leaves none half-written; a
run whose Parquet files are missing is made again from its CSV files, or
simulated again without them).

A rig "follows" its profile when MAXE < 0.012 rad (the paper's bound, Table
III), the schedule slips by less than 20 ms and the profile finished
(twin.validation.robustness.holds). A configuration may draw rigs only inside
RIG_ENVELOPE (below) unless it says `faulty_rig = true`; every run that
stopped following is flagged in the manifest ("follows": false) and counted
in the last line, whatever the configuration.

Parquet, not HDF5: it is columnar and compressed, read directly by pyarrow,
pandas, polars and most ML data loaders, and its writer (pyarrow) already
ships with rerun-sdk, where HDF5 would add h5py. One file per run, written by
the worker that made the run from the samples it holds (no CSV parsed, no
serial merge at the end: a single merged file cost a fifth of the build),
in a Hive-partitioned folder, which every one of those readers takes as one
table with a ``split`` column: ``pyarrow.parquet.read_table("DIR/imu")``,
``pandas.read_parquet("DIR/imu")``, ``polars.scan_parquet("DIR/imu/**/*.parquet",
hive_partitioning=True)``; a filter on split reads only that folder.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import multiprocessing
import os
import shutil
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np

from twin import extras
from twin import output
from twin.cli import Parser, Terminated, interrupted_exit
from twin.output import atomic_file
from twin.errors import InputError
from twin.params import default_path, read_toml
from twin.runfolder import csvio, layout

# What a configuration may name, and the kind of each (see assets/params/dataset.toml).
CHOICES = {"wave": ("regular", "irregular"), "axis": ("pitch", "roll"), "spectrum": ("jonswap", "pierson-moskowitz")}
RANGES = (
    "significant_height_m", "peak_period_s", "gyro_noise_scale", "accel_noise_scale",
    "coulomb_friction_n_m", "encoder_noise_rms_rad", "duration_s",
    "cogging_amplitude_n_m", "cogging_phase_rad",
)  # fmt: skip
# The largest disturbances a rig of a dataset may have unless its
# configuration says faulty_rig = true: those of the default configuration
# (up to 1 mN m friction, 0.5 mN m cogging, 0.5 mrad encoder noise), with which
# 98 of 100 runs keep MAXE < 0.012 rad on the shipped controller, the worst at
# 0.030 rad (docs/fidelity.md). A key a configuration does not draw takes the
# shipped motor.toml / encoder.toml value, inside the envelope.
# Past it, rigs that stop following are common, and asking for them is asking
# for a faulty rig on purpose.
RIG_ENVELOPE = {"coulomb_friction_n_m": 0.001, "cogging_amplitude_n_m": 0.0005, "encoder_noise_rms_rad": 0.0005}
SPLITS = ("train", "validation", "test")


def load_config(path: str | Path | None = None) -> dict[str, Any]:
    """The dataset configuration, checked: unknown keys, empty ranges, bad choices refused."""
    path = Path(path) if path is not None else default_path("dataset")
    cfg = read_toml(path)
    out: dict[str, Any] = {"seed": 0, "split": {"train": 0.7, "validation": 0.15, "test": 0.15}, "faulty_rig": False}
    for key, value in cfg.items():
        where = f"{path}: key '{key}'"
        if key == "seed":
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise InputError(f"{where}: must be a non-negative integer")
            out[key] = value
        elif key == "faulty_rig":
            if not isinstance(value, bool):
                raise InputError(f"{where}: must be true or false")
            out[key] = value
        elif key == "split":
            if not isinstance(value, dict) or set(value) != set(SPLITS) or any(not isinstance(v, (int, float)) or v < 0 for v in value.values()):
                raise InputError(f"{where}: needs train, validation and test fractions >= 0")
            if abs(sum(value.values()) - 1.0) > 1e-9:
                raise InputError(f"{where}: the fractions must add up to 1")
            out[key] = {k: float(v) for k, v in value.items()}
        elif key in CHOICES:
            options = [value] if isinstance(value, str) else value
            if not isinstance(options, list) or not options:
                raise InputError(f"{where}: an empty choice")
            for o in options:
                if o not in CHOICES[key]:
                    raise InputError(f"{where}: unknown value {o!r} (use {', '.join(CHOICES[key])})")
            out[key] = options
        elif key in RANGES:
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                value = [value, value]
            if not (isinstance(value, list) and len(value) == 2 and all(isinstance(v, (int, float)) for v in value)):
                raise InputError(f"{where}: expected a number or a [low, high] range")
            if value[0] > value[1]:
                raise InputError(f"{where}: empty range [{value[0]}, {value[1]}]")
            if value[0] < 0:
                raise InputError(f"{where}: must not be negative")
            out[key] = [float(value[0]), float(value[1])]
        else:
            raise InputError(f"{where}: unknown key")
    for key in ("wave", "axis", "duration_s"):
        if key not in out:
            raise InputError(f"{path}: missing key '{key}'")
    if out["duration_s"][0] <= 0:
        raise InputError(f"{path}: key 'duration_s': must be positive")
    if not out["faulty_rig"]:
        for key, limit in RIG_ENVELOPE.items():
            if key in out and out[key][1] > limit:
                raise InputError(f"{path}: key '{key}': up to {out[key][1]:g} reaches past the {limit:g} within which the "
                                 "twin's rig keeps following its profile (docs/fidelity.md); set faulty_rig = true to draw such rigs on purpose")
    return out


def draw_run(cfg: dict[str, Any], index: int) -> dict[str, Any]:
    """The run's parameters and seed, from SeedSequence([dataset seed, index]) in a fixed order."""
    rng = np.random.default_rng(np.random.SeedSequence([cfg["seed"], index]))
    run: dict[str, Any] = {"index": index, "seed": int(rng.integers(0, 2**31 - 1))}
    for key in ("wave", "axis", "spectrum"):
        if key in cfg:
            run[key] = cfg[key][int(rng.integers(len(cfg[key])))]
    for key in RANGES:
        if key in cfg:
            lo, hi = cfg[key]
            run[key] = float(rng.uniform(lo, hi)) if hi > lo else lo
    run["duration_s"] = round(run["duration_s"], 2)  # whole table steps
    return run


def splits(cfg: dict[str, Any], n_runs: int) -> list[str]:
    """Each run's split, from a seeded permutation of the indices."""
    order = np.random.default_rng(np.random.SeedSequence([cfg["seed"], 2**32 - 1])).permutation(n_runs)
    counts = np.floor(np.array([cfg["split"][s] for s in SPLITS]) * n_runs).astype(int)
    counts[0] = n_runs - counts[1:].sum()
    labels = np.repeat(np.array(SPLITS), counts)
    out = [""] * n_runs
    for rank, i in enumerate(order):
        out[i] = str(labels[rank])
    return out


def run_params(run: dict[str, Any], base):
    """The shipped parameters (a twin.Params) with the run's drawn values, each set in the dataclass its file loads into."""
    irregular = dataclasses.replace(base.irregular_wave, **{k: run[k] for k in ("spectrum", "significant_height_m", "peak_period_s")
                                                             if k in run})
    scales = {"gyro_noise_density_rad_s_rthz": run.get("gyro_noise_scale"), "accel_noise_density_m_s2_rthz": run.get("accel_noise_scale")}
    imu_params = dataclasses.replace(base.imu, **{k: tuple(v * f for v in getattr(base.imu, k)) for k, f in scales.items() if f is not None})
    motor = dataclasses.replace(base.motor, **{k: run[k] for k in ("coulomb_friction_n_m", "cogging_amplitude_n_m", "cogging_phase_rad")
                                               if k in run})
    encoder = base.encoder
    if "encoder_noise_rms_rad" in run:
        encoder = dataclasses.replace(encoder, noise_rms_rad=run["encoder_noise_rms_rad"])
    return dataclasses.replace(base, irregular_wave=irregular, imu=imu_params, motor=motor, encoder=encoder)


def run_folder(root: Path, index: int) -> Path:
    return root / "runs" / f"run_{index:04d}"


def run_outcome(root: Path, index: int) -> dict[str, Any]:
    """How the run's rig tracked, from its meta.json: Table III metrics, slip, finished, and whether it follows."""
    from twin.validation.robustness import holds

    meta = json.loads((run_folder(root, index) / "meta.json").read_text())
    out = {"tracking": meta["tracking"], "slip_s": meta["slip"]["seconds"], "finished": meta["finished"]}
    return {**out, "follows": holds({**out["tracking"], **out})}


IMU_DIR = "imu"
MCAP_DIR = "mcap"  # --export mcap
TABLES = ("imu", "trace", "profile")  # one Hive-partitioned Parquet folder each
# The columns of each run's Parquet files, after run, wave and axis.
IMU_COLUMNS = ("gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z")
RAW_COLUMNS = ("raw_gyro_x", "raw_gyro_y", "raw_gyro_z", "raw_accel_x", "raw_accel_y", "raw_accel_z")
GROUNDTRUTH_COLUMNS = ("p_x", "p_y", "p_z", "q_w", "q_x", "q_y", "q_z", "v_x", "v_y", "v_z",
                       "b_w_x", "b_w_y", "b_w_z", "b_a_x", "b_a_y", "b_a_z")  # fmt: skip
IMU_CSV, RAW_CSV, GROUNDTRUTH_CSV = layout.IMU_DATA, layout.IMU_RAW, layout.GROUNDTRUTH_DATA


def piece_path(root: Path, index: int, split: str, table: str = IMU_DIR) -> Path:
    return root / table / f"split={split}" / f"run_{index:04d}.parquet"


def find_piece(root: Path, index: int, table: str = IMU_DIR) -> Path | None:
    """The run's Parquet file of a table in whichever split folder it is, or None."""
    for split in SPLITS:
        p = piece_path(root, index, split, table)
        if p.exists():
            return p
    return None


def has_csv(root: Path, index: int) -> bool:
    folder = run_folder(root, index)
    return all((folder / f).exists() for f in ("trace.csv", "profile.csv", IMU_CSV, RAW_CSV, GROUNDTRUTH_CSV))


def complete(root: Path, index: int) -> bool:
    """The run needs no simulation: its meta.json is there, and its Parquet files or the CSV files they come from."""
    if not (run_folder(root, index) / "meta.json").exists():
        return False
    return all(find_piece(root, index, t) is not None for t in TABLES) or has_csv(root, index)


def check_csv_choice(root: Path, csv: bool) -> None:
    """Refuse to grow or resume a dataset with the other --csv choice: its runs would differ in form."""
    marker = root / "dataset.json"
    if marker.exists():
        old = json.loads(marker.read_text()).get("csv", True)  # datasets from before --csv have their CSV files
        if old != csv:
            raise InputError(f"{root}: was built {'with' if old else 'without'} --csv; give the same choice (or choose a new folder)")


def _labelled(run: dict[str, Any], columns: dict[str, np.ndarray]):
    """A run's rows as a pyarrow table: run, wave and axis first, then the columns as given."""
    import pyarrow as pa

    n = len(next(iter(columns.values())))

    def label(value: str):  # a constant string column, dictionary-encoded (as Parquet stores it anyway)
        return pa.DictionaryArray.from_arrays(np.zeros(n, dtype=np.int8), pa.array([value]))

    cols = {"run": np.full(n, run["index"], dtype=np.int32), "wave": label(run["wave"]), "axis": label(run["axis"])}
    cols.update(columns)
    return pa.table(cols)


def imu_table(run: dict[str, Any], timestamp_ns: np.ndarray, imu_cols: np.ndarray, gt_cols: np.ndarray, raw: np.ndarray):
    """One run's IMU rows: samples (N x 6), ground truth (N x 16) and counts (N x 6) as mav0's CSV files hold them."""
    from twin.data.filters import true_angle_rad

    cols = {"timestamp_ns": np.asarray(timestamp_ns, dtype=np.int64)}
    cols.update({name: imu_cols[:, j] for j, name in enumerate(IMU_COLUMNS)})
    cols.update({name: gt_cols[:, j] for j, name in enumerate(GROUNDTRUTH_COLUMNS)})
    cols["angle_rad"] = true_angle_rad(gt_cols[:, 3:7], run["axis"])
    cols.update({name: np.asarray(raw[:, j], dtype=np.int16) for j, name in enumerate(RAW_COLUMNS)})
    return _labelled(run, cols)


def rows_table(run: dict[str, Any], columns: dict[str, np.ndarray]):
    """One run's trace or profile rows, every column float64 (NaN where the CSV cell is empty)."""
    return _labelled(run, {name: np.asarray(c, dtype=np.float64) for name, c in columns.items()})


def write_piece(root: Path, run: dict[str, Any], table, kind: str = IMU_DIR) -> Path:
    import pyarrow.parquet as pq

    path = piece_path(root, run["index"], run["split"], kind)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_file(path, "wb") as f:
        # Dictionary encoding only where it pays (the labels): tried on unique floats it costs 3x the write.
        pq.write_table(table, f, compression="zstd", use_dictionary=["wave", "axis"])
    return path


def _float_columns(path: Path) -> dict[str, np.ndarray]:
    """A CSV's columns by header name as float64, empty cells NaN (trace.csv, profile.csv)."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    names = path.read_text().split("\n", 1)[0].strip().split(",")
    table = pacsv.read_csv(path, convert_options=pacsv.ConvertOptions(column_types={n: pa.float64() for n in names}))
    return {n: table.column(n).to_numpy() for n in names}


def pieces_from_folder(root: Path, run: dict[str, Any]) -> None:
    """The run's Parquet files from its run folder's CSV files (a streamed run, or one whose worker stopped before writing them)."""
    folder = run_folder(root, run["index"])
    d = np.loadtxt(folder / IMU_CSV, delimiter=",", comments="#", ndmin=2)
    g = np.loadtxt(folder / GROUNDTRUTH_CSV, delimiter=",", comments="#", ndmin=2)
    raw = np.loadtxt(folder / RAW_CSV, delimiter=",", comments="#", ndmin=2, dtype=np.int64)
    write_piece(root, run, imu_table(run, d[:, 0].astype(np.int64), d[:, 1:], g[:, 1:], raw[:, 1:]))
    write_piece(root, run, rows_table(run, _float_columns(folder / "trace.csv")), "trace")
    write_piece(root, run, rows_table(run, _float_columns(folder / "profile.csv")), "profile")


def mcap_path(root: Path, index: int) -> Path:
    return root / MCAP_DIR / f"run_{index:04d}.mcap"


def build_run(root: str, run: dict[str, Any], csv: bool = False, export: str | None = None) -> dict[str, Any]:
    """Make one run folder and its Parquet files (in a worker process), and its MCAP file with export="mcap".
    Returns the run with its wall time."""
    root_p = Path(root)
    with output.building(root_p):  # in a worker process too: the dataset's files are its own
        return _build_run(root_p, run, csv, export)


def _build_run(root_p: Path, run: dict[str, Any], csv: bool, export: str | None) -> dict[str, Any]:
    from twin.sim import runner
    from twin.sim.rigparams import load_params

    t0 = time.perf_counter()
    opts = runner.RunOptions(run["wave"], run["axis"], run["seed"], run["duration_s"])
    try:
        result = runner.execute(opts, run_params(run, load_params(axes=(run["axis"],))), run_folder(root_p, run["index"]), csv=csv)
    finally:
        output.release_claims()  # a failed run holds its folder no longer than it runs
    s, pose = result.imu_samples, result.pose
    if s is None:  # a streamed (long) run keeps no rows in memory; it wrote its CSV files
        pieces_from_folder(root_p, run)
    else:  # the very arrays the CSV files are (or would be) written from
        gt = np.column_stack([pose["p_RS_R"], pose["q_RS"], pose["v_RS_R"], s.gyro_bias_rad_s, s.accel_bias_m_s2])
        imu_cols = np.column_stack([s.gyro_rad_s, s.accel_m_s2])
        write_piece(root_p, run, imu_table(run, s.timestamps_ns(), imu_cols, gt, s.raw))
        write_piece(root_p, run, rows_table(run, result.trace_columns), "trace")
        write_piece(root_p, run, rows_table(run, result.profile_columns), "profile")
    if export == "mcap":  # from the same arrays (a streamed run: from its CSV files)
        from twin.data import export as twin_export

        mcap_path(root_p, run["index"]).parent.mkdir(exist_ok=True)
        twin_export.write(twin_export.from_run_result(result), "mcap", mcap_path(root_p, run["index"]))
    return {**run, "wall_s": time.perf_counter() - t0}


def _exit_with_parent(parent_pid: int) -> None:
    """Worker initializer: end this worker when the build that started it is gone (killed, say).

    A process pool's workers otherwise wait for work forever once their parent dies.
    Ctrl-C is the parent's to handle: a worker that took it would report the
    interrupt as its run's result and go on to the next run.
    """
    import signal
    import threading

    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


# What a client needs to join a cluster that has token authentication (on by default since Ray 2.61).
RAY_TOKEN_FIX = ("copy the output of `ray get-auth-token` on the cluster's head node to ~/.ray/auth_token here, "
                 "or set RAY_AUTH_TOKEN_PATH to a file holding it (or RAY_AUTH_TOKEN to the token)")


def connect_ray(address: str | None):
    """Join the Ray cluster at address (None: start a local one); the ray module, connected.

    Called before anything is written, so a cluster this client cannot join
    leaves no trace of the dataset.
    """
    ray = extras.require("ray", "--executor ray")
    from ray.exceptions import AuthenticationError

    # Ray's C++ client logs a warning line per refused RPC; the refusal is said once, below.
    os.environ.setdefault("RAY_BACKEND_LOG_LEVEL", "error")
    try:
        ray.init(address=address, include_dashboard=False, log_to_driver=False, configure_logging=False)
    except AuthenticationError:
        raise InputError(f"the Ray cluster at {address} refused this client: no authentication token, or not the cluster's; {RAY_TOKEN_FIX}") from None
    except (ConnectionError, ValueError, RuntimeError) as e:
        raise InputError(f"cannot reach the Ray cluster at {address}: {e}") from None
    return ray


def execute(executor: str, workers: int, root: Path, todo: list[dict[str, Any]], csv: bool = False, export: str | None = None):
    """Build the runs, yielding each as it completes: local process workers, or Ray tasks.

    With executor "ray", connect_ray has joined the cluster already. Each run
    writes only its own folder from its own seed, so where and in which order
    it runs changes no byte of the dataset.
    """
    if executor == "local":
        if not todo:
            return
        pool = ProcessPoolExecutor(max_workers=workers, initializer=_exit_with_parent, initargs=(os.getpid(),))
        try:
            futures = [pool.submit(build_run, str(root), r, csv, export) for r in todo]
            for fut in as_completed(futures):
                yield fut.result()
        except BaseException:  # a failed run or Ctrl-C: no further run starts, the ones under way are stopped
            pool.shutdown(wait=False, cancel_futures=True)
            workers_left = multiprocessing.active_children()
            for worker in workers_left:
                worker.terminate()  # its partial run folder is removed by the next build (twin/output.py)
            for worker in workers_left:
                worker.join(5.0)
            raise
        pool.shutdown()
        return
    import ray

    def build_on_node(root_s: str, run: dict[str, Any], csv: bool, export: str | None) -> dict[str, Any]:
        return {**build_run(root_s, run, csv, export), "node": ray.get_runtime_context().get_node_id()}

    try:
        task = ray.remote(build_on_node)
        pending = [task.remote(str(root.resolve()), r, csv, export) for r in todo]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            yield ray.get(ready[0])
    finally:
        ray.shutdown()


def place_pieces(root: Path, runs: list[dict[str, Any]]) -> Path:
    """Every run's Parquet files present and in its split's folders (a dataset grown by --runs changes the splits)."""
    for run in runs:
        if any(find_piece(root, run["index"], t) is None for t in TABLES):
            pieces_from_folder(root, run)  # complete() promised the CSV files
        for table in TABLES:
            p = find_piece(root, run["index"], table)
            want = piece_path(root, run["index"], run["split"], table)
            if p != want:
                want.parent.mkdir(parents=True, exist_ok=True)
                os.replace(p, want)
    return root / IMU_DIR


def check_root(root: Path, cfg: dict[str, Any]) -> None:
    """Refuse an output folder that holds something else or another dataset."""
    marker = root / "dataset.json"
    if root.exists() and not root.is_dir():
        raise InputError(f"{root}: exists and is not a folder; choose a new folder")
    if marker.exists():
        try:
            old = json.loads(marker.read_text())
        except (OSError, ValueError) as e:
            raise InputError(f"{root}: its dataset.json cannot be read ({e}); choose a new folder") from None
        # A dataset that holds no run yet (its first build failed or was stopped) takes the new configuration.
        if not isinstance(old, dict) or (old.get("config") != cfg and built_runs(root)):
            raise InputError(f"{root}: holds another dataset (its dataset.json has another configuration or seed)")
    elif root.exists() and any(p.name not in ("runs", *TABLES) and not p.name.startswith(".") for p in root.iterdir()):
        raise InputError(f"{root}: not empty and not a dataset; choose a new folder")


def built_runs(root: Path) -> list[int]:
    """The indices of the run folders already complete under root/runs."""
    return sorted(int(p.name[4:]) for p in (root / "runs").glob("run_[0-9]*") if (p / "meta.json").exists())


def _remove_if_empty(root: Path, keep_root: bool) -> None:
    """Take back what a first build made when it made no run: dataset.json, the stopped runs' locks and
    partial folders, and the folders left empty (nothing else is touched)."""
    if built_runs(root):
        return
    (root / "dataset.json").unlink(missing_ok=True)
    for leftover in (root / "runs").glob(".run_*"):  # twin/output.py's .NAME.lock and .NAME.PID.xxx.partial of the runs stopped
        if leftover.is_dir() and leftover.name.endswith(".partial"):
            shutil.rmtree(leftover, ignore_errors=True)
        elif leftover.name.endswith(".lock"):
            leftover.unlink(missing_ok=True)
    for sub in (*TABLES, "runs"):
        for d in sorted((root / sub).glob("**/"), key=lambda p: len(p.parts), reverse=True):
            with contextlib.suppress(OSError):  # only empty folders go
                d.rmdir()
    if not keep_root:
        with contextlib.suppress(OSError):
            root.rmdir()


def main(argv: list[str] | None = None) -> int:
    parser = Parser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, required=True, help="number of runs")
    parser.add_argument("--out", required=True, help="dataset folder")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="worker processes (default: one per core)")
    parser.add_argument("--config", default=None, help="configuration TOML (default assets/params/dataset.toml)")
    parser.add_argument("--executor", default="local", help="local (process workers, default) or ray (DIR on a filesystem every node mounts at the same path)")
    parser.add_argument("--address", default=None, help="with --executor ray: the cluster's address (HOST:PORT); default: start a local one")
    parser.add_argument("--csv", action="store_true", help="also write each run's CSV files (as python -m twin.run does) beside its Parquet rows")
    parser.add_argument("--export", default=None, help="mcap: also write each run as ROS 2 MCAP, DIR/mcap/run_NNNN.mcap (docs/exports.md)")
    args = parser.parse_args(argv)
    if args.executor not in ("local", "ray"):
        raise InputError(f"unknown executor '{args.executor}': use local or ray")
    if args.export not in (None, "mcap"):
        raise InputError(f"unknown --export '{args.export}': use mcap")
    if args.runs < 1:
        raise InputError(f"--runs must be at least 1, got {args.runs}")
    if args.workers < 1:
        raise InputError(f"--workers must be at least 1, got {args.workers}")
    cfg = load_config(args.config)
    root = Path(args.out)
    fresh = not root.exists()
    output.hold(root)  # one build of a folder at a time
    check_root(root, cfg)
    first = fresh or not any(root.iterdir())  # a first build, into a new or empty folder
    try:
        with output.building(root):  # its files are the dataset's own (check_root), not single outputs
            return _build(args, cfg, root)
    except KeyboardInterrupt as e:
        if first:
            _remove_if_empty(root, keep_root=not fresh)
        n = sum(complete(root, i) for i in range(args.runs)) if root.exists() else 0
        how = "terminated" if isinstance(e, Terminated) else "interrupted"
        print(f"{how}: {n} of {args.runs} runs are complete in {root} and kept; the same command goes on from there"
              if n else f"{how} before any run was complete; nothing was kept", file=sys.stderr)
        return interrupted_exit(e)
    except BaseException:
        if first:  # a failed first build (e.g. a configuration no run accepts) leaves nothing behind
            _remove_if_empty(root, keep_root=not fresh)
        raise


def _build(args, cfg: dict[str, Any], root: Path) -> int:
    """main's work once the arguments and the folder are accepted."""
    check_csv_choice(root, args.csv)
    if args.executor == "ray":
        connect_ray(args.address)
    (root / "runs").mkdir(parents=True, exist_ok=True)
    csvio.write_json(root / "dataset.json", {"config": cfg, "csv": args.csv})
    built = built_runs(root)
    if built and max(built) >= args.runs:
        # imu/ reads as one table: runs left out of the manifest would still be in it.
        raise InputError(f"{root}: holds runs up to run_{max(built):04d}; --runs must be at least {max(built) + 1} (or choose a new folder)")
    split_of = splits(cfg, args.runs)
    runs = [{**draw_run(cfg, i), "split": split_of[i]} for i in range(args.runs)]
    # A run without the MCAP asked for is made again (the same bytes as before, from its seed).
    todo = [r for r in runs if not complete(root, r["index"]) or (args.export and not mcap_path(root, r["index"]).exists())]
    for stale in (root / "runs").glob(".run_*"):  # a killed build's partial folders
        shutil.rmtree(stale, ignore_errors=True)
    for table in TABLES:  # and partial Parquet files
        for stale in (root / table).glob("*/.*.tmp"):
            stale.unlink()
    for stale in (root / MCAP_DIR).glob(".*.tmp"):  # and MCAP files
        stale.unlink()
    for stale in root.glob(".params.*"):  # and the parameter files that builds before twin.Params wrote
        shutil.rmtree(stale, ignore_errors=True)
    for r in todo:  # and the Parquet files of a run it had not finished (made again below, in the run's split)
        for table in TABLES:
            while (stale := find_piece(root, r["index"], table)) is not None:
                stale.unlink()
    print(f"{args.runs} runs, {len(runs) - len(todo)} already complete; building {len(todo)} with {args.workers} worker(s)")
    t0 = time.perf_counter()
    done_sim_s = 0.0
    tty = sys.stderr.isatty()
    per_node: dict[str, int] = {}
    for k, r in enumerate(execute(args.executor, args.workers, root, todo, args.csv, args.export), 1):
        done_sim_s += r["duration_s"]
        if "node" in r:
            per_node[r["node"]] = per_node.get(r["node"], 0) + 1
        wall = time.perf_counter() - t0
        left = wall / k * (len(todo) - k)
        line = f"  {k}/{len(todo)} runs  {done_sim_s / wall:6.1f} simulated s per wall s  {left:5.0f} s left"
        if tty:
            print("\r" + line, end="", file=sys.stderr, flush=True)
        elif k == len(todo) or k % max(1, len(todo) // 10) == 0:
            print(line, file=sys.stderr, flush=True)
    if todo and tty:
        print(file=sys.stderr)
    if per_node:
        print(f"ray: {len(todo)} runs on {len(per_node)} node(s): "
              + ", ".join(f"{node[:8]} {n}" for node, n in sorted(per_node.items())))
    parquet = place_pieces(root, runs)
    manifest = {
        "config": cfg,
        "runs": [{**r, "folder": str(run_folder(Path("."), r["index"])),
                  **{table: str(piece_path(Path("."), r["index"], r["split"], table)) for table in TABLES},
                  **({"mcap": str(mcap_path(Path("."), r["index"]))} if mcap_path(root, r["index"]).exists() else {}),
                  **run_outcome(root, r["index"])} for r in runs],
    }
    csvio.write_json(root / "manifest.json", manifest)
    wall = time.perf_counter() - t0
    total = sum(r["duration_s"] for r in todo)
    lost = sum(not r["follows"] for r in manifest["runs"])
    print(f"wrote {root}/manifest.json and {parquet}/, trace/, profile/ ({total:.0f} simulated s in {wall:.1f} s: {total / max(wall, 1e-9):.1f}x real time); "
          f"{lost} of {len(runs)} runs' rigs stopped following the profile (MAXE >= 0.012 rad or slip >= 20 ms: \"follows\": false)")
    return 0
