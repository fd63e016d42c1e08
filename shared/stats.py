"""Order statistics shared by every report (the experiments, the loop and intake stats).

:func:`percentile` is the one definition of a percentile in the project: linear
interpolation between the closest ranks (numpy's default, Hyndman & Fan's type 7), so
the median of an even count is the mean of the middle two and the figures agree with
``np.percentile`` wherever the analysis uses it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable


def percentile(values: Iterable[float], q: float) -> float:
    """The ``q``-th percentile (0–100) of ``values`` (NaNs left out); NaN if none is left."""
    data = sorted(float(v) for v in values if not math.isnan(v))
    if not data:
        return math.nan
    pos = (len(data) - 1) * q / 100.0
    lo = math.floor(pos)
    hi = min(lo + 1, len(data) - 1)
    if pos == lo or data[hi] == data[lo]:
        return data[lo]  # also keeps inf (a "never" counted as a value) out of inf − inf
    return data[lo] + (data[hi] - data[lo]) * (pos - lo)
