"""Latency-mitigation protocols as blocks that know neither the clock nor the transport.

The Remote (:mod:`.remote`) turns operator samples into messages (:mod:`.messages`); the Edge
(:mod:`.edge`) turns messages and the robot's state into a reference for the controller.
"""

from .edge import Edge, Liveness, PlanJob, Reference
from .messages import SCHEMA_VERSION, Message, MessageError
from .remote import PROTOCOLS, CommitRemote, DirectRemote, SegmentRemote, WaypointRemote
from .tree import TreeRemote

PROTOCOLS["tree"] = TreeRemote  # the hierarchy of shared motions (teleseg.cloud.tree)

__all__ = ["PROTOCOLS", "SCHEMA_VERSION", "CommitRemote", "DirectRemote", "Edge", "Liveness",
           "Message", "MessageError", "PlanJob", "Reference", "SegmentRemote", "TreeRemote",
           "WaypointRemote"]
