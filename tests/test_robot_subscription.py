"""The robot's subscription client against the human daemon's subscriber table,
both sans-IO: leases, renewal, ping/pong clock sync, stop and resubscribe."""

from __future__ import annotations

from hrc.human.subscriptions import SubscriberTable
from hrc.robot.subscription import SubscriptionClient
from hrc.wire import ControlDatagram, Hello, Status, decode_datagram

ROBOT = ("127.0.0.1", 40000)
MS = 1_000_000


def table() -> SubscriberTable:
    return SubscriberTable(
        0x1234,
        allow=("127.0.0.1/32",),
        lease_s=3.0,
        max_subscribers=4,
        hello=lambda lease_ms: Hello(
            software="t", markers=("a", "b", "c", "d", "e"), lease_ms=lease_ms
        ),
        status=lambda: Status(uptime_s=1.0),
    )


def exchange(
    client: SubscriptionClient, t: SubscriberTable, now: int, human_offset: int = 0
) -> None:
    for data in client.due(now):
        for reply, _ in t.handle(data, ROBOT, now + human_offset, now + human_offset):
            d = decode_datagram(reply)
            assert isinstance(d, ControlDatagram)
            client.handle(d, now + 100_000)


def test_subscribe_renew_keeps_the_lease_alive() -> None:
    c, t = SubscriptionClient(lease_ms=3000), table()
    for k in range(0, 20_000, 10):
        exchange(c, t, k * MS)
        assert t.targets(k * MS) == [ROBOT]
    assert c.hello is not None and c.granted_ms == 3000
    assert 15 <= c.counters["subscribes"] <= 25  # every ~1 s


def test_lease_is_capped_by_the_daemon_and_renewal_follows() -> None:
    c, t = SubscriptionClient(lease_ms=60_000), table()
    exchange(c, t, 0)
    assert c.granted_ms == 3000
    exchange(c, t, 900 * MS)
    exchange(c, t, 1100 * MS)
    assert c.counters["subscribes"] == 2


def test_clock_offset_from_pings() -> None:
    c, t = SubscriptionClient(), table()
    offset = 7_000_000_000
    for k in range(5):
        exchange(c, t, k * 1000 * MS + 1, human_offset=offset)
    best = c.clock.best
    assert best is not None
    assert abs(best.offset_ns - offset) < 100_000


def test_stop_then_resubscribe() -> None:
    c, t = SubscriptionClient(), table()
    exchange(c, t, 0)
    for data, _ in t.stop_datagrams("restart"):
        d = decode_datagram(data)
        assert isinstance(d, ControlDatagram)
        c.handle(d, 10 * MS)
    assert c.hello is None
    exchange(c, t, 600 * MS)
    assert c.hello is not None
    assert t.targets(600 * MS) == [ROBOT]
