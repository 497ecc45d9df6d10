"""The one loader of the single-table parameter files (twin.params.load): the same refusals for every file."""

from __future__ import annotations

import pytest

from twin.errors import InputError
from twin.params import default_path
from twin.rig.encoder import load_encoder
from twin.rig.plant import load_motor, load_mount
from twin.sensor.imu_config import load_imu

LOADERS = {"encoder": load_encoder, "motor": load_motor, "mount": load_mount, "imu": load_imu}
# One value each dataclass's check refuses, the key it names.
OUT_OF_RANGE = {"encoder": ("bits", "31"), "motor": ("resistance_ohm", "-1.0"), "mount": ("board_mass_kg", "0.0"),
                "imu": ("gyro_range_dps", "300")}


@pytest.mark.parametrize("name", sorted(LOADERS))
def test_the_shipped_file_loads_and_a_missing_table_is_one_line(name, tmp_path):
    assert LOADERS[name]() == LOADERS[name](default_path(name))
    empty = tmp_path / f"{name}.toml"
    empty.write_text("[other]\nx = 1\n")
    with pytest.raises(InputError, match=rf"^{empty}: no \[{name}\] table$"):
        LOADERS[name](empty)


@pytest.mark.parametrize("name", sorted(LOADERS))
def test_a_value_out_of_range_is_refused_naming_file_table_and_key(name, tmp_path):
    key, value = OUT_OF_RANGE[name]
    text = default_path(name).read_text()
    lines = [f"{key} = {value}" if line.split("=")[0].strip() == key else line for line in text.splitlines()]
    assert lines != text.splitlines()
    bad = tmp_path / f"{name}.toml"
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError) as e:
        LOADERS[name](bad)
    assert str(e.value).startswith(f"{bad} [{name}]") and key in str(e.value)
