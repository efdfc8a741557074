"""One parameter as a personality publishes it: name, default, MAV_PARAM_TYPE, the published
range and unit (see :mod:`sim.params` for where the tables come from)."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class ParamSpec:
    name: str
    value: float  # the default
    type: int  # MAV_PARAM_TYPE
    min: float | None = None  # published range (None: none published; the type's range)
    max: float | None = None
    unit: str = ""  # as the metadata spells it (PX4 @unit, ArduPilot @Units): "m/s", "cm", "s"

    def problem(self, value: float) -> str | None:
        """Why ``value`` is not accepted for this parameter (None when it is): a finite number
        within the published range, or the default itself (a few published defaults lie
        outside their own range as a "not set" value: PX4 ``BAT1_N_CELLS`` 0 with 1..16,
        ArduCopter ``MOT_BAT_VOLT_MAX`` 0 with 6..53; a ground station writing the defaults
        back must not be refused)."""
        if not math.isfinite(value):
            return f"{self.name} must be a finite number, got {value!r}"
        if value == self.value:
            return None
        lo = -math.inf if self.min is None else self.min
        hi = math.inf if self.max is None else self.max
        if not lo <= value <= hi:
            return f"{self.name} must be within {_num(lo)}..{_num(hi)}, got {value!r}"
        return None


def _num(x: float) -> str:
    return "" if math.isinf(x) else f"{x:g}"
