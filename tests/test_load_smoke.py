"""Short smokes of the load benchmark and the soak (the integrator runs the long ones:
``hrc-robot bench load`` and ``hrc-robot soak --minutes 30``)."""

from __future__ import annotations

import pytest

from hrc.bench import load, soak


@pytest.mark.slow
def test_load_smoke_counts_every_datagram_and_steps_every_accepted_frame() -> None:
    r = load.run(streams=3, rate_hz=200.0, seconds=1.0)
    assert r.sent == 3 * 200
    assert r.lost_at_socket == 0, load.format_table(r)
    assert r.accepted == 200 and r.steps == r.accepted  # stream 0: the whole path
    assert r.unknown_sender == 400  # the others are refused at the address check
    assert not r.other_drops
    assert r.servo_idle.get("ticks", 0) > 100 and r.servo_load.get("ticks", 0) > 100
    assert "lost at the socket 0" in load.format_table(r)


@pytest.mark.slow
def test_soak_smoke_is_flat_and_leaves_nothing_behind() -> None:
    r = soak.run(minutes=0.12, sample_s=1.0)
    assert r.ok, soak.format_table(r)
    assert len(r.samples) >= 5
    assert r.samples[-1]["frames"] > 300
    assert r.final["status"]["steps"] == r.final["status"]["frames"]
    assert '"ok": true' in soak.to_json(r)
