"""`python -m workbench ...` is the same as `sfmwb ...` (and works under torchrun)."""

import sys

from workbench.cli import main

sys.exit(main())
