"""smactl: the open controller stack for shape-memory-alloy actuated devices.

The installed import names live under this one namespace: ``smactl.controller`` (the control
math, workflows, runtime and CLI), ``smactl.drivers`` (the MCU link and the tracker clients) and
``smactl.sim`` (the simulated bench). In the repository the three are the top-level folders
``controller/``, ``drivers/`` and ``sim/``; ``smactl/`` holds symbolic links to them, so one
tree serves both the repository's layout and an import name that does not squat generic names
(``controller``, ``drivers``, ``sim``) in a user's environment.
"""

from __future__ import annotations

from importlib import metadata as _metadata

try:
    __version__ = _metadata.version("smactl")
except _metadata.PackageNotFoundError:  # a checkout on sys.path without an install
    __version__ = "0+unknown"
