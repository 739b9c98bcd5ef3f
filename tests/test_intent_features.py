import numpy as np
import pytest

from hrc.robot.intent.features import FEATURE_SPEC_VERSION, N_FEATURES, FeatureBuilder
from hrc.wire.frame import FrameDatagram


def frame(session: int, t_ns: int, base: float = 0.0) -> FrameDatagram:
    return FrameDatagram(
        session_id=session,
        seq=1,
        t_send_ns=t_ns,
        t_glove_ns=t_ns,
        t_mocap_ns=t_ns,
        mocap_frame=1,
        glove_counter=1,
        pressures=(1, 2, 3, 4, 255),
        positions=tuple(base + k for k in range(15)),
    )


def test_order_and_dt():
    fb = FeatureBuilder()
    a = fb.from_frame(frame(7, 1_000_000_000)).copy()
    assert N_FEATURES == 21 and FEATURE_SPEC_VERSION == 1
    assert a[:15].tolist() == list(range(15))
    assert a[15:20].tolist() == [1, 2, 3, 4, 255]
    assert a[20] == 0.0
    b = fb.from_frame(frame(7, 1_012_000_000))
    assert b[20] == pytest.approx(0.012)


def test_session_change_and_reset_restart_dt():
    fb = FeatureBuilder()
    fb.from_frame(frame(7, 1_000_000_000))
    assert fb.from_frame(frame(8, 1_020_000_000))[20] == 0.0
    fb.reset()
    assert fb.build([0.0] * 15, [0] * 5, 2_000_000_000)[20] == 0.0
    assert fb.build([0.0] * 15, [0] * 5, 1_000_000_000)[20] == 0.0  # clock stepped back


def test_normalisation_in_place_same_buffer():
    mean = np.arange(21, dtype=np.float32)
    std = np.full(21, 2.0, dtype=np.float32)
    fb = FeatureBuilder(mean, std)
    out1 = fb.build(np.arange(15, dtype=np.float32), [15, 16, 17, 18, 19], 5)
    assert np.allclose(out1[:20], 0.0)
    assert out1[20] == pytest.approx(-10.0)
    out2 = fb.build(np.zeros(15, dtype=np.float32), [0] * 5, 6)
    assert out1 is out2 and fb.normalised


@pytest.mark.parametrize(
    ("mean", "std"), [([0.0] * 21, None), ([0.0] * 20, [1.0] * 20), ([0.0] * 21, [0.0] * 21)]
)
def test_bad_normalisation(mean, std):
    with pytest.raises(ValueError, match=r"mean|std"):
        FeatureBuilder(mean, std)
