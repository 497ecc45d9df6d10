"""The virtual device on a pseudo-terminal (thin command over twin.virtual_device).

Run with --help for the options; the module's docstring has the details.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from twin.virtual_device import main  # noqa: E402
from twin.cli import run_main  # noqa: E402

if __name__ == "__main__":
    raise SystemExit(run_main(main))
