"""Quality of service per use: state streams, events, commands, the e-stop (docs/bus.md)."""

from __future__ import annotations

from dataclasses import dataclass

import zenoh

__all__ = ["COMMAND", "ESTOP", "EVENT", "STREAM", "Qos"]


@dataclass(frozen=True)
class Qos:
    """Congestion control, priority and express flag of a publication or query."""

    congestion_control: zenoh.CongestionControl
    priority: zenoh.Priority
    express: bool = False


STREAM = Qos(zenoh.CongestionControl.DROP, zenoh.Priority.DATA)
"""State streams (tracker samples, robot state, process image, sim truth): latest wins."""
EVENT = Qos(zenoh.CongestionControl.BLOCK, zenoh.Priority.DATA)
"""Device and controller events: every one matters."""
COMMAND = Qos(zenoh.CongestionControl.BLOCK, zenoh.Priority.INTERACTIVE_HIGH)
"""Command queries (their replies follow the query's QoS)."""
ESTOP = Qos(zenoh.CongestionControl.BLOCK, zenoh.Priority.REAL_TIME, express=True)
"""The e-stop: highest priority, sent at once without batching."""
