"""Test helper: a copy of a parameter file with one value changed (twin.params.set_keys)."""

from pathlib import Path

from twin.params import set_keys


def edited(src: Path, dst: Path, key: str, value: str) -> Path:
    """Write src with `key = value` to dst (src may be dst) and return dst."""
    dst.write_text(set_keys(Path(src).read_text(), {key: value}, str(src)))
    return dst
