"""``python -m bench_planner PATH_OR_MODULE ...``: the same as the ``bench-planner`` command."""

import sys

from .cli import main

sys.exit(main())
