"""Link types hrc writes into capture files (tcpdump.org LINKTYPE_* values).

One capture concept per link type, so a reader can dispatch on the record alone.
"""

from __future__ import annotations

import enum
from typing import Final

#: Raw IPv4 packets: the UDP datagrams exchanged by the daemons.
LINKTYPE_RAW: Final[int] = 101
#: Glove serial reads: one record per read, payload = the bytes that read returned.
LINKTYPE_USER0: Final[int] = 147
#: Mocap frames: one record per frame, a msgpack body (defined by the mocap layer).
LINKTYPE_USER1: Final[int] = 148
#: Extra sensor samples (generic BLE sensors): a msgpack body (hrc.human.sensor_record).
LINKTYPE_USER2: Final[int] = 149


class LinkType(enum.IntEnum):
    """The same values as an enum, for logging and ``match``."""

    RAW = LINKTYPE_RAW
    USER0 = LINKTYPE_USER0
    USER1 = LINKTYPE_USER1
    USER2 = LINKTYPE_USER2

    #: Readable aliases for what hrc stores under each link type.
    UDP = LINKTYPE_RAW
    GLOVE_SERIAL = LINKTYPE_USER0
    MOCAP = LINKTYPE_USER1
    SENSOR = LINKTYPE_USER2
