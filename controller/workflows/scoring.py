"""The one score of a reference run: its second period.

Every run the workflows score (Table 2's references in ``reproduce`` and ``tune``, the
validation sine in commissioning, the studies in benchmarks/) is two periods of a periodic
reference from a cold, straight beam; the first period is the start-up, the second is scored:

- ``rms_error_deg``: RMS of reference − true angle over the second period;
- ``rms_volts``: RMS of the applied voltage over it;
- ``rms_dvolts``: RMS of the voltage's change per cycle over it (the chatter measure);
- ``overshoot_deg``: the largest true − reference over the *first* period (0 if none), the
  cold start's overshoot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from smactl.controller.runtime.lockstep import RunResult


@dataclass(frozen=True)
class PeriodScore:
    rms_error_deg: float
    rms_volts: float
    rms_dvolts: float
    overshoot_deg: float


def second_period(result: RunResult, freq_hz: float) -> PeriodScore:
    """The score of a two-period run of a reference at ``freq_hz`` (module docstring)."""
    p = 1.0 / freq_hz
    w = result.window(p, 2 * p)
    dv = np.diff(result.volts[w])
    chatter = float(np.sqrt(np.mean(dv * dv))) if dv.size else 0.0
    first = result.window(0.0, p)
    over = float(np.max(result.true_deg[first] - result.reference_deg[first])) \
        if np.any(first) else 0.0
    return PeriodScore(result.rms_error_deg(p, 2 * p), result.rms_volts(p, 2 * p), chatter,
                       max(over, 0.0))
