"""The run folder's writers (twin/runfolder/csvio.py): one chunked CSV writer, one JSON rule.

Checked against Python's own csv and json modules (the independent readers)."""

import csv
import io
import json
import math
from pathlib import Path

import numpy as np

from twin.runfolder import csvio


def _columns(n, rng):
    return [np.arange(n, dtype=np.int64) * 1_000_000, rng.normal(size=n), np.where(rng.random(n) < 0.2, np.nan, rng.normal(size=n))]


def test_chunked_file_is_the_one_piece_file_however_cut(tmp_path):
    """A streamed run appends a second at a time, a one-piece run writes one chunk: the same bytes."""
    rng = np.random.default_rng(3)
    cols = _columns(1000, rng)
    csvio.write_headed(tmp_path / "whole.csv", "t [ns],a [rad],b [rad]", cols)
    w = csvio.CsvAppender.create(tmp_path / "cut.csv", "t [ns],a [rad],b [rad]")
    for lo, hi in ((0, 1), (1, 1), (1, 333), (333, 999), (999, 1000)):  # an empty chunk included
        w.add([c[lo:hi] for c in cols])
    w.close()
    whole = (tmp_path / "whole.csv").read_bytes()
    assert whole == (tmp_path / "cut.csv").read_bytes()
    rows = list(csv.reader(io.StringIO(whole.decode())))
    assert rows[0] == ["t [ns]", "a [rad]", "b [rad]"] and len(rows) == 1001
    for r, t, a, b in zip(rows[1:], *cols):  # shortest round trip: the same doubles back; NaN an empty cell
        assert int(r[0]) == t and float(r[1]) == a and (r[2] == "" if math.isnan(b) else float(r[2]) == b)


def test_json_is_strict_with_nan_as_null(tmp_path):
    data = {"mae_rad": float("nan"), "peak": np.float32(1.5), "n": np.int64(7), "inf": -math.inf,
            "rows": np.array([1.0, np.nan]), "path": Path("a/b"), 3: (1, 2)}
    csvio.write_json(tmp_path / "m.json", data)
    text = (tmp_path / "m.json").read_text()
    assert text.endswith("}\n") and "NaN" not in text and "Infinity" not in text

    def refuse(token):
        raise ValueError(token)

    back = json.loads(text, parse_constant=refuse)  # a strict reader: no NaN or Infinity tokens
    assert back == {"mae_rad": None, "peak": 1.5, "n": 7, "inf": None, "rows": [1.0, None], "path": "a/b", "3": [1, 2]}
