"""Import a CSV or MATLAB .mat log into a hardware run folder (thin command over twin.import_log).

Run with --help for the options; the module's docstring has the details.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from twin.import_log import main  # noqa: E402
from twin.cli import run_main  # noqa: E402

if __name__ == "__main__":
    raise SystemExit(run_main(main))
