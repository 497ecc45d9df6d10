"""Test helpers: a copy of a parameter file with values changed (twin.params.set_keys),
and the ideal rig that analytic truths describe."""

from pathlib import Path

from twin.params import default_path, set_keys


def edited(src: Path, dst: Path, key: str, value: str) -> Path:
    """Write src with `key = value` to dst (src may be dst) and return dst."""
    dst.write_text(set_keys(Path(src).read_text(), {key: value}, str(src)))
    return dst


def ideal_motor(folder: Path) -> Path:
    """motor.toml without Coulomb friction or cogging, written into folder.

    For tests whose truth is eq. (16) or smooth rigid-body motion; the shipped
    motor's friction and cogging are tested on their own."""
    dst = Path(folder) / "ideal_motor.toml"
    text = set_keys(default_path("motor").read_text(),
                    {"coulomb_friction_n_m": "0.0", "cogging_amplitude_n_m": "0.0"}, "motor.toml")
    dst.write_text(text)
    return dst


def noiseless_encoder(folder: Path) -> Path:
    """encoder.toml without noise (exact counts), written into folder."""
    dst = Path(folder) / "noiseless_encoder.toml"
    return edited(default_path("encoder"), dst, "noise_rms_rad", "0.0")


def ideal_rig_args(folder: Path) -> list[str]:
    """twin.run options for the ideal rig: no friction, no cogging, no encoder noise."""
    return ["--motor-params", str(ideal_motor(folder)), "--encoder-params", str(noiseless_encoder(folder))]
