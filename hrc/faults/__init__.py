"""Fault injection for tests and benchmarks: a seedable, sans-IO model of a bad
network (``FaultModel``) and an asyncio UDP relay that applies it between two
real daemons (``FaultRelay``)."""

from __future__ import annotations

from hrc.faults.model import FaultModel, FaultSpec, garbage_datagram
from hrc.faults.relay import FaultRelay

__all__ = ["FaultModel", "FaultRelay", "FaultSpec", "garbage_datagram"]
