"""CSV and JSON files of the run folder and of profiles, written atomically (reading is twin/csvread.py's)."""

from __future__ import annotations

import io
import json
import math
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from twin.output import atomic_file
from twin.sea.profile import MotionProfile


def meta_path(csv_path: str | Path) -> Path:
    """The JSON metadata file written beside a profile CSV."""
    return Path(csv_path).with_suffix(".json")


def format_columns(columns: dict[str, np.ndarray]) -> bytes:
    """CSV bytes (header line plus rows) of equal-length numeric columns.

    Floats are written in their shortest round-trip form (reading a value back
    gives the same double), integers as integers, NaN as an empty cell (what a
    run lacks is left empty). pyarrow's C++ writer does the formatting: about
    3x faster than numpy.savetxt, which matters for 10 kHz traces.
    """
    import pyarrow as pa
    import pyarrow.csv as pacsv

    names = list(columns)
    arrays = [_arrow_array(pa, np.asarray(columns[n])) for n in names]
    buf = io.BytesIO()
    buf.write((",".join(names) + "\n").encode())
    if arrays and len(arrays[0]):
        pacsv.write_csv(pa.table(arrays, names=[f"c{i}" for i in range(len(names))]), buf, pacsv.WriteOptions(include_header=False))
    return buf.getvalue()


def _arrow_array(pa, a: np.ndarray):
    """A pyarrow array over a numeric column's own buffer, NaN as null.

    Floats and integers are wrapped with Array.from_buffers rather than
    pa.array: that conversion imports numpy.ma and probes for pandas, 11 ms
    of a 1.1 s run. Other types (bool) still go through pa.array.
    """
    if np.issubdtype(a.dtype, np.floating):
        a = np.ascontiguousarray(a, dtype=np.float64)
        nan = np.isnan(a)
        nulls = int(np.count_nonzero(nan))
        validity = pa.py_buffer(np.packbits(~nan, bitorder="little")) if nulls else None
        return pa.Array.from_buffers(pa.float64(), len(a), [validity, pa.py_buffer(a)], null_count=nulls)
    if np.issubdtype(a.dtype, np.integer):
        a = np.ascontiguousarray(a, dtype=np.int64)
        return pa.Array.from_buffers(pa.int64(), len(a), [None, pa.py_buffer(a)], null_count=0)
    return pa.array(a)


def write_columns(path: str | Path, columns: dict[str, np.ndarray]) -> None:
    data = format_columns(columns)
    with atomic_file(path, "wb") as f:
        f.write(data)


class CsvAppender:
    """A CSV file written as its header line and then chunks of rows: the run folder's one chunked writer.

    Each chunk is formatted as format_columns formats a whole file, so the
    file's bytes do not depend on how its rows were cut into chunks: a
    streamed run appends a second at a time, a one-piece run and a hardware
    run write one chunk (write_headed). `f` is an open binary file; the
    caller owns where it lives (a folder being filled, or an atomic_file).
    """

    def __init__(self, f, header: str):
        self._f = f
        f.write((header + "\n").encode())

    @classmethod
    def create(cls, path: str | Path, header: str) -> "CsvAppender":
        """A new file at path (inside a folder that is renamed into place once complete)."""
        return cls(open(path, "wb"), header)

    def add(self, columns: list[np.ndarray]) -> None:
        if len(columns[0]):
            self._f.write(format_columns({f"c{i}": c for i, c in enumerate(columns)}).split(b"\n", 1)[1])

    def close(self) -> None:
        self._f.close()


def write_headed(path: str | Path, header: str, columns: list[np.ndarray]) -> None:
    """A whole CSV file under a header line of its own (units in the names), written atomically in one chunk."""
    with atomic_file(path, "wb") as f:
        CsvAppender(f, header).add(columns)


def write_side_by_side(jobs: list[Callable[[], None]]) -> None:
    """Run independent file writers at once, all but the first on threads of their own.

    pyarrow's CSV formatter releases the GIL, so a run folder's files format
    in parallel (on two cores its 11 MB take 0.09 s instead of 0.15 s). Every
    writer runs to its end; the first failure is then raised.
    """
    errors: list[BaseException | None] = [None] * len(jobs)

    def work(i: int) -> None:
        try:
            jobs[i]()
        except BaseException as e:  # handed to the caller's thread below
            errors[i] = e

    threads = [threading.Thread(target=work, args=(i,)) for i in range(1, len(jobs))]
    for t in threads:
        t.start()
    if jobs:
        work(0)
    for t in threads:
        t.join()
    for e in errors:
        if e is not None:
            raise e


def write_json(path: str | Path, data: dict[str, Any]) -> None:
    """Every JSON file the project writes (meta.json, manifests, reports): strict JSON, written atomically.

    numpy values become Python ones, paths strings, and NaN or an infinity
    null (JSON has no NaN: a strict reader, jq or a browser, refuses the bare
    token json.dumps would write); two-space indent, a final newline.
    """
    text = json.dumps(to_jsonable(data), indent=2, allow_nan=False) + "\n"
    with atomic_file(path) as f:
        f.write(text)


def to_jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): to_jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [to_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return to_jsonable(x.tolist())
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, Path):
        return str(x)
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def write_profile(path: str | Path, profile: MotionProfile) -> None:
    """The profile CSV (time_s,angle_rad,rate_rad_s,accel_rad_s2[,heave...]) and its .json metadata."""
    write_columns(path, profile.columns())
    write_json(meta_path(path), profile.meta)
