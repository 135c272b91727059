"""``python -m mgrs_fmu.cli``: the ``mgrs`` command."""

import sys

from .commands import main

sys.exit(main())
