"""The lab's workflows as a library: identify, train, twin, tune, commission, reproduce.

Each workflow is a plain function with typed arguments and a typed result; it reports progress
through a callback or ``controller.runtime.progress`` and never prints, exits or parses a command
line. ``controller.cli`` is argparse around these functions, and printing. Lockstep runs with the
simulated devices (``simrun``) import sim/ lazily.
"""
