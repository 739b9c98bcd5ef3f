"""Link types hrc writes into capture files (tcpdump.org LINKTYPE_* values), and
the packet link types it reads UDP datagrams from.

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


# -- link types hrc reads UDP datagrams from (hrc.capture.demux), as other tools write them

#: BSD loopback: a 4-byte address family in the capturing host's byte order.
LINKTYPE_NULL: Final[int] = 0
#: Ethernet II (``tshark -i lo`` on Linux writes this), with or without 802.1Q tags.
LINKTYPE_ETHERNET: Final[int] = 1
#: Raw IP as some systems number DLT_RAW in their files (IPv4 or IPv6 by version).
LINKTYPE_RAW_DLT: Final[int] = 12
#: OpenBSD loopback: like NULL, the family in network byte order.
LINKTYPE_LOOP: Final[int] = 108
#: Linux "cooked" capture v1 (``-i any``): a 16-byte pseudo header.
LINKTYPE_LINUX_SLL: Final[int] = 113
#: Raw IPv4 only, raw IPv6 only.
LINKTYPE_IPV4: Final[int] = 228
LINKTYPE_IPV6: Final[int] = 229
#: Linux "cooked" capture v2 (newer ``-i any``): a 20-byte pseudo header.
LINKTYPE_LINUX_SLL2: Final[int] = 276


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
