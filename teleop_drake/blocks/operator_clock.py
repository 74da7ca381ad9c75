"""OperatorClock: the time, for the operator models that take it as an input."""

from __future__ import annotations

from pydrake.systems.framework import LeafSystem


class OperatorClock(LeafSystem):
    """Outputs the time: ``time_s`` (1, s)."""

    def __init__(self):
        super().__init__()
        self.time_output = self.DeclareVectorOutputPort(
            "time_s",
            1,
            lambda context, out: out.SetAtIndex(0, context.get_time()),
            prerequisites_of_calc={self.time_ticket()},
        )
