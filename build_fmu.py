"""Build dist/LumbarExtensor.fmu: ``python build_fmu.py [-o FILE] [--no-shim]``."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from nrm.fmi.build import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
