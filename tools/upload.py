"""Upload a profile and the controller parameters to the device (thin command over twin.upload).

Run with --help for the options; the module's docstring has the details.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from twin.upload import main  # noqa: E402
from twin.cli import run_main  # noqa: E402

if __name__ == "__main__":
    raise SystemExit(run_main(main))
