"""`Plan`: what CF-Gen hands to the contact-flow sampler, a reference and the tick it starts at."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from oc_drake.contact_flow import FlowTargets
from oc_drake.reference import Reference


@dataclass(frozen=True)
class Plan:
    """A reference segment placed on the control clock.

    Attributes:
        reference: the dense segment.
        start_tick: the control tick (``round(t / 0.02)``) at which frame 0 of ``reference`` applies.
        targets: the reference packed for sampling (made once, here).
    """

    reference: Reference
    start_tick: int
    targets: FlowTargets = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "targets", FlowTargets.from_reference(self.reference))
        for value in (*vars(self.reference).values(), self.targets.frames):
            if isinstance(value, np.ndarray):
                value.flags.writeable = False

    def __copy__(self) -> Plan:
        return self

    def __deepcopy__(self, memo: dict[int, object]) -> Plan:
        """A plan is immutable (its arrays are read-only), so Drake's state copies share it instead of copying MBs per tick."""
        return self

    def frame(self, tick: int) -> int:
        """The reference frame index of control tick ``tick``."""
        return int(tick) - self.start_tick
