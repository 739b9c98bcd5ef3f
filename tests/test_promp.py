"""ProMP: closed-form fit without padding, exact row counts, conditioning, file format."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hrc.errors import ConfigError
from hrc.robot.promp import DEFAULT_NAMES, fit_promp, load, n_rows

A = np.array([0.0, -0.3, -0.5, 0.0, 0.8, 0.0])
B = np.array([0.6, 0.2, -1.0, 0.3, 0.4, -0.5])


def mj(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return 10 * x**3 - 15 * x**4 + 6 * x**5


def demo_params(seed: int, n: int, t_lo: int = 1541, t_hi: int = 2926) -> list[dict[str, Any]]:
    """Per-demo timing (onset/offset, length), amplitude and goal variation."""
    rng = np.random.default_rng(seed)
    return [
        {
            "T": int(rng.integers(t_lo, t_hi + 1)),
            "goal": B + rng.normal(0.0, 0.08, 6),
            "amp": 1.0 + rng.normal(0.0, 0.05),
            "on": rng.uniform(0.0, 0.1),
            "off": rng.uniform(0.9, 1.0),
            "grip": rng.uniform(150.0, 300.0),
            "grip_on": rng.uniform(0.35, 0.45),
        }
        for _ in range(n)
    ]


def evaluate(p: dict[str, Any], s: np.ndarray) -> np.ndarray:
    """A minimum-jerk joint move and a gripper close, at phases ``s``."""
    x = mj((s - p["on"]) / (p["off"] - p["on"]))[:, None]
    joints = A + p["amp"] * (p["goal"] - A) * x
    grip = 850.0 + (p["grip"] - 850.0) * mj((s - p["grip_on"]) / 0.3)
    return np.column_stack([joints, grip])


def demos_of(params: list[dict[str, Any]]) -> list[np.ndarray]:
    return [evaluate(p, np.linspace(0.0, 1.0, p["T"])) for p in params]


PARAMS = demo_params(1, 20)
DEMOS = demos_of(PARAMS)
MODEL = fit_promp(DEMOS)


def true_mean(n: int) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n)
    return np.mean([evaluate(p, s) for p in PARAMS], axis=0)


def test_fit_recovers_mean_without_padding() -> None:
    assert len({d.shape[0] for d in DEMOS}) > 10  # really ragged
    mean = MODEL.mean_trajectory(duration_s=4.0)
    err = mean - true_mean(len(mean))
    assert np.sqrt(np.mean(err[:, :6] ** 2)) < 1e-3
    assert np.abs(err[:, :6]).max() < 0.01
    assert np.sqrt(np.mean(err[:, 6] ** 2)) < 2.0  # gripper units, 0..850
    assert MODEL.duration_s == pytest.approx(np.mean([d.shape[0] - 1 for d in DEMOS]) * 0.004)
    assert MODEL.names == DEFAULT_NAMES
    assert MODEL.mean_w.shape == (105,)
    assert MODEL.cov_w.shape == (105, 105)


def test_padding_like_the_thesis_is_worse() -> None:
    longest = max(d.shape[0] for d in DEMOS)
    padded = [np.vstack([d, np.repeat(d[-1:], longest - len(d), axis=0)]) for d in DEMOS]
    err = fit_promp(padded).mean_trajectory(duration_s=4.0) - true_mean(1001)
    assert np.sqrt(np.mean(err[:, :6] ** 2)) > 0.03


def test_default_duration_replays_a_single_demo_row_for_row() -> None:
    demo = DEMOS[0]
    one = fit_promp([demo])
    mean = one.mean_trajectory()
    assert mean.shape == demo.shape
    assert np.abs(mean[:, :6] - demo[:, :6]).max() < 1e-3
    assert np.allclose(one.std_trajectory(), 0.0, atol=1e-3)


@settings(max_examples=200, deadline=None)
@given(st.floats(min_value=0.001, max_value=60.0), st.sampled_from([0.004, 0.002, 0.01, 0.001]))
def test_row_count_is_exact(duration: float, dt: float) -> None:
    n = n_rows(duration, dt)
    assert n == round(duration / dt) + 1
    assert abs((n - 1) * dt - duration) <= dt / 2 + 1e-12
    if n <= 15001:  # keep the hypothesis run short
        mean = MODEL.mean_trajectory(duration_s=duration, dt=dt)
        assert mean.shape == (n, 7)
        assert MODEL.std_trajectory(duration_s=duration, dt=dt).shape == (n, 7)
        assert np.allclose(mean[0], MODEL.mean_trajectory(duration_s=1.0)[0], rtol=0, atol=1e-9)


def test_thesis_arange_off_by_one_is_avoided() -> None:
    # the thesis' np.arange(0, 0.004 * n, 0.004) has n + 1 elements for some n
    bad = [n for n in range(1, 3000) if len(np.arange(0, 0.004 * n, 0.004)) != n]
    assert bad
    for n in bad[:20]:
        assert MODEL.mean_trajectory(duration_s=(n - 1) * 0.004).shape == (n, 7)


def test_std_small_where_demos_agree_large_where_they_vary() -> None:
    sd = MODEL.std_trajectory(duration_s=4.0)
    # all demos start at A and end at different goals
    assert np.all(sd[0, :6] < 1e-3)
    assert np.all(sd[-1, :6] > 0.03)
    assert np.all(sd[-1, :6] > 50 * sd[0, :6])
    # gripper: open at the start in every demo, closed to 150..300 at the end
    assert sd[0, 6] < 2.0
    assert sd[-1, 6] > 20.0


def test_std_matches_full_covariance_on_a_short_grid() -> None:
    phi = MODEL.basis(np.linspace(0.0, 1.0, 26))
    full = np.kron(np.eye(7), phi)  # (7T, 7B), dim-major rows
    var = np.einsum("ij,jk,ik->i", full, MODEL.cov_w, full).reshape(7, 26).T
    assert np.allclose(MODEL.std_trajectory(duration_s=0.1), np.sqrt(np.clip(var, 0, None)))


def test_basis_rows_are_normalised() -> None:
    phi = MODEL.basis(np.linspace(-5.0, 6.0, 101))
    assert phi.shape == (101, 15)
    assert np.allclose(phi.sum(axis=1), 1.0)
    assert np.all(phi >= 0)


def test_condition_on_final_waypoint() -> None:
    q_final = MODEL.mean_trajectory()[-1] + np.r_[0.05, -0.04, 0.03, 0.02, -0.05, 0.04, 30.0]
    cond = MODEL.condition(q_final, sigma=1e-6)
    mean = cond.mean_trajectory()
    assert np.abs(mean[-1, :6] - q_final[:6]).max() < 1e-3
    assert abs(mean[-1, 6] - q_final[6]) < 1e-3
    # the default sigma (0.01 rad std) is softer: the residual shrinks by ~sigma / prior var
    soft = MODEL.condition(q_final).mean_trajectory()[-1]
    before = np.abs(MODEL.mean_trajectory()[-1] - q_final)
    assert np.all(np.abs(soft - q_final) < 0.2 * before)
    assert np.all(cond.std_trajectory()[-1] < MODEL.std_trajectory()[-1])
    assert np.allclose(mean[0, :6], A, atol=1e-3)  # the start stays where demos agreed
    assert np.linalg.eigvalsh(cond.cov_w)[0] >= -1e-9 * np.linalg.eigvalsh(cond.cov_w)[-1]


def test_condition_start_and_mid_phase() -> None:
    q0 = np.r_[A + 0.01, 850.0]
    mid = MODEL.mean_trajectory(duration_s=4.0)[500] + 0.02
    cond = MODEL.condition(mid, sigma=1e-6, at_phase=0.5)
    assert np.abs(cond.mean_trajectory(duration_s=4.0)[500] - mid).max() < 1e-3
    start = MODEL.condition_start(q0, sigma=1e-10)
    # demos agreed on the start (std ~1e-4 rad): the prior resists, a tiny sigma still moves it
    before = np.abs(MODEL.mean_trajectory()[0] - q0)[:6]
    after = np.abs(start.mean_trajectory()[0] - q0)[:6]
    assert np.all(after < 0.5 * before)
    weak = np.abs(MODEL.condition_start(q0).mean_trajectory()[0] - q0)[:6]
    assert np.all(weak > 0.9 * before)
    for bad in (np.zeros(6), np.full(7, np.nan)):
        with pytest.raises(ConfigError):
            MODEL.condition(bad)
    with pytest.raises(ConfigError):
        MODEL.condition(q0, at_phase=1.5)
    with pytest.raises(ConfigError):
        MODEL.condition(q0, sigma=0.0)


def test_temporal_scaling_keeps_the_shape() -> None:
    short = MODEL.mean_trajectory(duration_s=4.0)
    long = MODEL.mean_trajectory(duration_s=8.0)
    assert short.shape == (1001, 7)
    assert long.shape == (2001, 7)
    assert np.allclose(long[::2], short, rtol=0, atol=1e-9)
    assert np.allclose(MODEL.std_trajectory(duration_s=8.0)[::2], MODEL.std_trajectory(4.0))


def test_sampling_is_deterministic_and_centred() -> None:
    a = MODEL.sample(np.random.default_rng(7), duration_s=1.0)
    b = MODEL.sample(np.random.default_rng(7), duration_s=1.0)
    c = MODEL.sample(np.random.default_rng(8), duration_s=1.0)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    rng = np.random.default_rng(0)
    samples = np.stack([MODEL.sample(rng, duration_s=0.4) for _ in range(400)])
    mean, sd = MODEL.mean_trajectory(0.4), MODEL.std_trajectory(0.4)
    assert np.all(np.abs(samples.mean(axis=0) - mean) <= 4 * sd / 20 + 1e-6)


def test_fit_of_20_long_demos_completes() -> None:
    model = fit_promp(demos_of(demo_params(2, 20, 1900, 2100)))
    assert np.all(np.isfinite(model.mean_w))


def test_fit_rejects_bad_demos() -> None:
    with pytest.raises(ConfigError):
        fit_promp([])
    with pytest.raises(ConfigError):
        fit_promp([np.zeros((10, 7)), np.zeros((10, 6))])
    with pytest.raises(ConfigError):
        fit_promp([np.full((10, 7), np.nan)])
    with pytest.raises(ConfigError):
        fit_promp([np.zeros((1, 7))])
    with pytest.raises(ConfigError):
        fit_promp([np.zeros((10, 3))])  # 3 dims need names
    three = fit_promp([np.zeros((10, 3))], names=["a", "b", "c"])
    assert three.mean_trajectory(duration_s=0.04).shape == (11, 3)


def test_durations_are_checked() -> None:
    for bad in (0.0, -1.0, float("nan"), float("inf"), 1e9):
        with pytest.raises(ConfigError):
            MODEL.mean_trajectory(duration_s=bad)
    with pytest.raises(ConfigError):
        MODEL.mean_trajectory(dt=0.0)


def test_model_is_immutable() -> None:
    with pytest.raises(ValueError, match="read-only"):
        MODEL.mean_w[0] = 1.0


# --- file format ---------------------------------------------------------------------


def test_save_load_round_trip_is_exact(tmp_path: Path) -> None:
    path = tmp_path / "wave.npz"
    MODEL.save(path)
    back = load(path)
    assert np.array_equal(back.mean_w, MODEL.mean_w)
    assert np.array_equal(back.cov_w, MODEL.cov_w)
    for f in ("duration_s", "n_basis", "width", "margin", "dims", "names"):
        assert getattr(back, f) == getattr(MODEL, f)
    assert np.array_equal(back.mean_trajectory(), MODEL.mean_trajectory())
    with zipfile.ZipFile(path) as zf:
        assert sorted(zf.namelist()) == ["cov_w.npy", "mean_w.npy", "meta.npy"]
    meta = json.loads(str(np.load(path)["meta"]))
    assert meta["format"] == "hrc.promp"
    assert meta["version"] == 1
    assert meta["dt"] == 0.004
    assert meta["created_by"].startswith("hrc ")


def write(path: Path, arrays: dict[str, Any]) -> None:
    with path.open("wb") as f:
        np.savez(f, **arrays)


def good_fields() -> dict[str, Any]:
    meta = {
        "format": "hrc.promp",
        "version": 1,
        "dims": 7,
        "names": list(DEFAULT_NAMES),
        "n_basis": 15,
        "width": MODEL.width,
        "margin": 0.0,
        "duration_s": MODEL.duration_s,
        "dt": 0.004,
        "created_by": "test",
    }
    return {"meta": meta, "mean_w": np.array(MODEL.mean_w), "cov_w": np.array(MODEL.cov_w)}


def write_fields(path: Path, fields: dict[str, Any]) -> None:
    arrays = {k: v for k, v in fields.items() if k != "meta"}
    if "meta" in fields:
        m = fields["meta"]
        arrays["meta"] = np.array(m if isinstance(m, str) else json.dumps(m))
    write(path, arrays)


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        (lambda f: f["meta"].update(version=2), "version"),
        (lambda f: f["meta"].update(dims=6, names=list(DEFAULT_NAMES[:6])), "mean_w"),
        (lambda f: f["meta"].update(names=["a"] * 7), "meta.names"),
        (lambda f: f["meta"].update(width=-1.0), "meta.width"),
        (lambda f: f["meta"].update(duration_s=float("nan")), "meta.duration_s"),
        (lambda f: f["meta"].pop("dt"), "meta.dt"),
        (lambda f: f.update(meta="{not json"), "meta"),
        (lambda f: f["mean_w"].__setitem__(3, np.inf), "mean_w"),
        (lambda f: f.update(cov_w=f["cov_w"][:-1]), "cov_w"),
        (lambda f: f["cov_w"].__setitem__((0, 1), f["cov_w"][0, 1] + 1.0), "symmetric"),
        (lambda f: f.update(cov_w=f["cov_w"] - 10 * np.eye(105)), "semi-definite"),
        (lambda f: f.update(mean_w=f["mean_w"].astype(np.float32)), "float64"),
        (lambda f: f.pop("cov_w"), "arrays must be"),
        (lambda f: f.update(extra=np.zeros(1)), "arrays must be"),
    ],
)
def test_load_names_the_file_and_the_problem(tmp_path: Path, change: Any, needle: str) -> None:
    fields = good_fields()
    change(fields)
    path = tmp_path / "bad.npz"
    write_fields(path, fields)
    with pytest.raises(ConfigError) as exc:
        load(path)
    assert str(path) in str(exc.value)
    assert needle in str(exc.value)


def test_load_of_missing_or_non_zip_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"missing\.npz"):
        load(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ConfigError, match=r"junk\.npz"):
        load(tmp_path / "junk.npz")


def load_error(path: Path) -> str | None:
    """The ConfigError's message, None when the file loads; anything else propagates."""
    try:
        load(path)
    except ConfigError as e:
        return str(e)
    return None


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=8) | st.dictionaries(st.text(max_size=5), inner),
    max_leaves=10,
)
arrays_any = st.one_of(
    st.integers(0, 3)
    .flatmap(lambda nd: st.lists(st.integers(0, 110), min_size=nd, max_size=nd).map(tuple))
    .flatmap(
        lambda shape: st.sampled_from([np.float64, np.float32, np.int64, np.bool_]).map(
            lambda dt: np.ones(shape, dtype=dt) * np.float64(-0.5)
        )
    ),
    st.sampled_from(["x", "nan"]).map(np.array),
)
META_KEYS = list(good_fields()["meta"])


@settings(
    max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_corrupt_fields_raise_only_config_error(tmp_path: Path, data: st.DataObject) -> None:
    fields = good_fields()
    for _ in range(data.draw(st.integers(1, 3))):
        target = data.draw(st.sampled_from(["meta", "mean_w", "cov_w", "drop_meta_key"]))
        if target == "meta":
            fields["meta"][data.draw(st.sampled_from(META_KEYS))] = data.draw(json_values)
        elif target == "drop_meta_key":
            fields["meta"].pop(data.draw(st.sampled_from(META_KEYS)), None)
        elif data.draw(st.booleans()):
            fields[target] = data.draw(arrays_any)
        elif fields[target].dtype == np.float64 and fields[target].size > 0:
            a = fields[target]
            idx = data.draw(st.integers(0, a.size - 1))
            a.flat[idx] = data.draw(st.floats(allow_nan=True, allow_infinity=True))
    path = tmp_path / "fuzz.npz"
    write_fields(path, fields)
    message = load_error(path)
    assert message is None or "fuzz.npz" in message


@settings(
    max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_corrupt_bytes_raise_only_config_error(tmp_path: Path, data: st.DataObject) -> None:
    path = tmp_path / "m.npz"
    MODEL.save(path)
    raw = bytearray(path.read_bytes())
    if data.draw(st.booleans()):
        raw = raw[: data.draw(st.integers(0, len(raw)))]
    for _ in range(data.draw(st.integers(1, 8))):
        if raw:
            # bias towards the headers and the central directory, not just array data
            n = len(raw) - 1
            where = (
                st.integers(0, n) | st.integers(0, min(n, 700)) | st.integers(max(0, n - 400), n)
            )
            raw[data.draw(where)] = data.draw(st.integers(0, 255))
    path.write_bytes(bytes(raw))
    message = load_error(path)
    assert message is None or "m.npz" in message
