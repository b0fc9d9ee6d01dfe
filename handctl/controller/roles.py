"""The fingers' roles in the local manipulation controller (set by the caller, e.g. the gait).

``PASSIVE`` fingers hold and move the object (force from the planner), the ``ACTIVE`` finger
touches it with a small force and may be given a tangential velocity (exploration), ``FREE``
fingers hold their joint targets. The kernels read the roles as the integers below.
"""

from __future__ import annotations

from enum import IntEnum


class Role(IntEnum):
    FREE = 0
    PASSIVE = 1
    ACTIVE = 2


FREE, PASSIVE, ACTIVE = int(Role.FREE), int(Role.PASSIVE), int(Role.ACTIVE)
