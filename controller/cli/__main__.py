"""``python -m smactl``: the same entry point as the ``smactl`` console script."""

import sys

from smactl.controller.cli.main import main

sys.exit(main())
