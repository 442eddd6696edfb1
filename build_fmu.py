"""Build the FMUs into dist/ (``python build_fmu.py [--fmu NAME] [-o FILE] [--no-shim]``),
with ``--ssp`` also the SSP packages (ssp/make_ssp.py)."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from nrm.fmi.build_cli import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
