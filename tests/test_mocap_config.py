"""Mocap configs: defaults, and every check names its field."""

from __future__ import annotations

import math

import pytest

from hrc.fingers import FINGERS
from hrc.mocap.config import (
    NoMocapConfig,
    OcclusionConfig,
    ReplayMocapConfig,
    SimMocapConfig,
    ViconMocapConfig,
)


def test_defaults() -> None:
    assert SimMocapConfig().kind == "sim" and SimMocapConfig().rate_hz == 100.0
    v = ViconMocapConfig()
    assert (v.kind, v.host, v.subject, v.markers) == ("vicon", "localhost:801", "glove2", FINGERS)
    assert v.table_markers == ("table1", "table2", "table3", "table4")
    assert (v.stream_mode, v.buffer_size) == ("server_push", 10)
    assert ReplayMocapConfig("x.pcap").kind == "replay"
    assert NoMocapConfig().kind == "none"
    assert OcclusionConfig().horizon_s == 0.1


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: SimMocapConfig(rate_hz=0.0), "rate_hz"),
        (lambda: SimMocapConfig(noise_mm=-1.0), "noise_mm"),
        (lambda: SimMocapConfig(occlusion_rate_hz=math.nan), "occlusion_rate_hz"),
        (lambda: SimMocapConfig(occlusion_s=(0.3, 0.1)), "occlusion_s"),
        (lambda: SimMocapConfig(occlusion_s=(0.0, 0.1)), "occlusion_s"),
        (lambda: ViconMocapConfig(host=""), "host"),
        (lambda: ViconMocapConfig(subject=""), "subject"),
        (lambda: ViconMocapConfig(markers=("a", "b")), "markers"),
        (lambda: ViconMocapConfig(markers=("a",) * 5), "markers"),
        (lambda: ViconMocapConfig(table_markers=("a", "b", "c")), "table_markers"),
        (lambda: ViconMocapConfig(stream_mode="push"), "stream_mode"),  # type: ignore[arg-type]
        (lambda: ViconMocapConfig(buffer_size=0), "buffer_size"),
        (lambda: ViconMocapConfig(buffer_size=True), "buffer_size"),
        (lambda: ViconMocapConfig(up_axis=(0.0, 0.0, 0.0)), "up_axis"),
        (lambda: ViconMocapConfig(backoff_initial_s=0.0), "backoff_initial_s"),
        (lambda: ViconMocapConfig(backoff_initial_s=10.0, backoff_max_s=1.0), "backoff_initial_s"),
        (lambda: ReplayMocapConfig(""), "capture_path"),
        (lambda: ReplayMocapConfig("x", speed=0.0), "speed"),
        (lambda: OcclusionConfig(horizon_s=-0.1), "horizon_s"),
        (lambda: OcclusionConfig(window_s=0.0), "window_s"),
        (lambda: OcclusionConfig(damping_s=0.0), "damping_s"),
    ],
)
def test_checks_name_the_field(make: object, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        make()  # type: ignore[operator]


def test_frozen() -> None:
    cfg = SimMocapConfig()
    with pytest.raises(AttributeError):
        cfg.seed = 3  # type: ignore[misc]
