"""Reading CSV files: the header and numeric columns, every failure one InputError line naming the file and its line.

The foundation of every stage that reads a user's or a run folder's CSV file
(profiles, hardware logs, traces); writing is twin/runfolder/csvio.py's.
"""

from __future__ import annotations

import array
import contextlib
import csv
from pathlib import Path

import numpy as np

from twin.errors import InputError


def _open_csv(path: Path, missing: str):
    """The file opened for csv.reader; utf-8-sig drops the byte-order mark that Excel writes before the header."""
    try:
        return path.open(newline="", encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputError(f"{path}: {missing}") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a folder, expected a CSV file") from None
    except OSError as e:
        raise InputError(f"{path}: cannot read ({e.strerror})") from None


@contextlib.contextmanager
def _reading(path: Path, reader):
    """Every failure while the rows are read is one InputError line naming the file and the line."""
    try:
        yield
    except UnicodeDecodeError as e:
        raise InputError(f"{path}: not a UTF-8 text file ({e.reason} at byte {e.start} of a block)") from None
    except csv.Error as e:  # e.g. a field over csv's 128 KiB limit, a NUL byte
        raise InputError(f"{path}: line {reader.line_num}: not a CSV row ({e})") from None
    except OSError as e:
        raise InputError(f"{path}: cannot read ({e.strerror})") from None


def read_rows(path: str | Path, expected: str = "", missing: str = "no such file") -> tuple[list[str], list[list[str]]]:
    """A CSV file's stripped header and its other rows, every failure one InputError line naming the file.

    expected names the header the caller wants, for the empty-file message;
    missing is the message for a path that does not exist.
    """
    path = Path(path)
    with _open_csv(path, missing) as f:
        reader = csv.reader(f)
        with _reading(path, reader):
            rows = list(reader)
    if not rows:
        raise InputError(f"{path}: empty file, expected a header line" + (f" with {expected}" if expected else ""))
    return [h.strip() for h in rows[0]], rows[1:]


def read_columns(path: str | Path, required: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Numeric columns by header name; every failure is one InputError line naming the file and its line.

    Extra columns are ignored, so a run folder's profile.csv is itself a valid input.
    Rows are parsed as they are read, into 8 bytes per number (a 10-million-row
    file holds 160 MB of columns, not gigabytes of strings); blank lines are skipped
    and the line numbers in messages are the file's own.
    """
    path = Path(path)
    with _open_csv(path, "no such file") as f:
        reader = csv.reader(f)
        with _reading(path, reader):
            header = [h.strip() for h in next(reader, [])]
            if not header:
                raise InputError(f"{path}: empty file, expected a header line with {','.join(required)}")
            for name in required:
                if name not in header:
                    raise InputError(f"{path}: missing column '{name}' (header has: {','.join(header)})")
            index = [header.index(name) for name in required]
            values = [array.array("d") for _ in required]
            for row in reader:
                if not any(c.strip() for c in row):
                    continue
                for name, j, column in zip(required, index, values):
                    try:
                        column.append(float(row[j]))
                    except (ValueError, IndexError):
                        cell = row[j] if j < len(row) else ""
                        raise InputError(f"{path}: line {reader.line_num}: column '{name}' is not a number: {cell[:40]!r}") from None
    return {name: np.frombuffer(column, dtype=float) for name, column in zip(required, values)}
