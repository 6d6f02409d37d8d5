"""Moved to :mod:`controller.runtime.cyclelog` (it maps the runtime's ``CycleRecord`` onto the
log's channels, so it sits above both). This alias stays only until the two callers the
workflows move rewrites (``controller/runtime/bench_live.py``, ``controller/cli/simrun.py``)
import the new path; delete it then, with its line in pyproject's ``ignored_imports``."""

from controller.runtime.cyclelog import mcu_record, records_of, write_cycle

__all__ = ["mcu_record", "records_of", "write_cycle"]
