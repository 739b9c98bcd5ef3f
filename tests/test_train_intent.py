"""The PyTorch side of the intent model: architecture, weight layout, packing,
truncated BPTT, determinism, the validation split and the progress bar."""

from __future__ import annotations

import io

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from hrc.errors import ConfigError  # noqa: E402
from hrc.learn.history import EpochRecord  # noqa: E402
from hrc.robot.intent.features import N_FEATURES  # noqa: E402
from hrc.robot.intent.model_spec import THESIS_LAYERS  # noqa: E402
from hrc.robot.intent.numpy_lstm import NumpyLstm  # noqa: E402
from hrc.train.determinism import (  # noqa: E402
    DEFAULT_THREADS,
    reproducibility_note,
    seeded,
)
from hrc.train.intent import (  # noqa: E402
    THESIS_PARAMS_KERAS,
    TrainConfig,
    _evaluate,
    split_groups,
    thesis_dropouts,
    train_intent,
)
from hrc.train.net import (  # noqa: E402
    IntentNet,
    from_stack_weights,
    to_stack_weights,
    whole_sequence_probs,
)
from hrc.train.progress import ProgressBar  # noqa: E402


def _net(sizes=(16, 8), seed=0, n_classes=3) -> IntentNet:
    torch.manual_seed(seed)
    net = IntentNet(N_FEATURES, sizes, (0.0,) * len(sizes), n_classes)
    # Non-zero second biases, so folding them into one is exercised.
    with torch.no_grad():
        for lstm in net.layers:
            lstm.bias_hh_l0.uniform_(-0.5, 0.5)
    return net.eval()


def _x(t: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(t, N_FEATURES)).astype(np.float32)


def test_thesis_parameter_count_keras_and_torch():
    net = IntentNet(N_FEATURES, THESIS_LAYERS, thesis_dropouts(6), 3)
    w = to_stack_weights(net)
    assert w.n_params() == THESIS_PARAMS_KERAS == 183_155
    # PyTorch keeps bias_ih and bias_hh: 4H more per layer.
    assert net.n_params() == 183_155 + 4 * sum(THESIS_LAYERS) == 184_499
    assert thesis_dropouts(6) == (0.2, 0.3, 0.3, 0.3, 0.3, 0.3)


def test_exported_weights_step_like_torch_runs_the_whole_sequence():
    # Independent of ONNX: the numpy reference with the converted weights.
    net = _net()
    x = _x(150)
    ref = NumpyLstm(to_stack_weights(net))
    steps = np.stack([ref.step(row).copy() for row in x])
    np.testing.assert_allclose(steps, whole_sequence_probs(net, x), atol=1e-5)


def test_weights_round_trip_through_the_numpy_layout():
    net = _net((12, 6, 4), seed=5)
    back = from_stack_weights(to_stack_weights(net)).eval()
    x = _x(60, 1)
    np.testing.assert_allclose(
        whole_sequence_probs(back, x), whole_sequence_probs(net, x), atol=1e-6
    )


def test_padding_never_reaches_a_shorter_sequence():
    net = _net()
    long_x, short_x = _x(80, 1), _x(30, 2)
    x = torch.zeros((2, 80, N_FEATURES))
    x[0], x[1, :30] = torch.from_numpy(long_x), torch.from_numpy(short_x)
    x[1, 30:] = 1e3  # garbage in the padding must not matter
    with torch.no_grad():
        logits, state = net(x, torch.tensor([80, 30]))
    alone = whole_sequence_probs(net, short_x)
    np.testing.assert_allclose(torch.softmax(logits[1, :30], -1).numpy(), alone, atol=1e-6)
    assert torch.all(logits[1, 30:] == net.dense.bias)  # padded rows: zeros through Dense
    # The final state is the state after the sequence's own last frame.
    with torch.no_grad():
        _, solo = net(torch.from_numpy(short_x)[None], torch.tensor([30]))
    torch.testing.assert_close(state[-1][0][:, 1], solo[-1][0][:, 0])


def test_truncated_bptt_windows_carry_the_exact_state():
    net = _net()
    x = torch.from_numpy(_x(100, 3))[None]
    with torch.no_grad():
        whole, _ = net(x, torch.tensor([100]))
        state, parts = None, []
        for a in range(0, 100, 32):
            b = min(a + 32, 100)
            out, state = net(x[:, a:b], torch.tensor([b - a]), state)
            parts.append(out)
    torch.testing.assert_close(torch.cat(parts, 1), whole, atol=1e-6, rtol=0)


def test_loss_is_the_mean_over_real_frames_only():
    net = _net()
    xs = [_x(50, 4), _x(20, 5)]
    ys = [
        np.random.default_rng(k).integers(0, 3, len(x)).astype(np.int64) for k, x in enumerate(xs)
    ]
    batch_loss, _ = _evaluate(net, xs, ys, batch_size=2)
    solo = [_evaluate(net, [x], [y], batch_size=1)[0] for x, y in zip(xs, ys, strict=True)]
    assert batch_loss == pytest.approx((solo[0] * 50 + solo[1] * 20) / 70, rel=1e-5)


def test_split_keeps_demonstrations_whole():
    groups = [f"d{k // 3}" for k in range(30)]  # 10 demos, 3 pieces each
    train, val = split_groups(groups, 0.2, seed=1)
    assert sorted(train + val) == list(range(30))
    assert {groups[i] for i in train}.isdisjoint({groups[i] for i in val})
    assert len({groups[i] for i in val}) == 2
    assert split_groups(groups, 0.2, seed=1) == (train, val)
    assert split_groups(groups, 0.0, seed=1)[1] == []
    assert split_groups(["only"] * 4, 0.5, seed=1)[1] == []  # one demo: nothing to hold out


def _toy(n: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Class = which of three features is high, with a little noise: learnable in seconds."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        y = np.repeat(rng.integers(0, 3, 4), 15).astype(np.int64)
        x = rng.normal(0, 0.3, (len(y), N_FEATURES)).astype(np.float32)
        x[np.arange(len(y)), y] += 3.0
        out.append((x, y))
    return out


def test_training_learns_and_is_deterministic():
    data = _toy(12, 0)
    groups = [f"g{k}" for k in range(12)]
    cfg = TrainConfig.small(sizes=(16,), dropouts=(0.0,), epochs=15, tbptt_steps=20)
    a = train_intent(data, ("stand", "wave", "grab"), groups, cfg)
    b = train_intent(data, ("stand", "wave", "grab"), groups, cfg)
    for la, lb in zip(a.weights.layers, b.weights.layers, strict=True):
        assert np.array_equal(la.w, lb.w) and np.array_equal(la.b, lb.b)
    assert [e.train_loss for e in a.history.epochs] == [e.train_loss for e in b.history.epochs]
    best = next(e for e in a.history.epochs if e.epoch == a.history.best_epoch)
    assert best.val_accuracy is not None and best.val_accuracy > 0.95
    assert a.history.epochs[-1].train_loss < a.history.epochs[0].train_loss / 3
    assert set(a.history.val_groups).isdisjoint(a.history.train_groups)
    assert len(a.val_indices) == 2
    # Normalisation from the training sequences only.
    train_rows = np.concatenate([data[i][0] for i in range(12) if i not in a.val_indices])
    np.testing.assert_allclose(a.mean, train_rows.mean(0), atol=1e-5)
    c = train_intent(
        data,
        ("stand", "wave", "grab"),
        groups,
        TrainConfig.small(sizes=(16,), dropouts=(0.0,), epochs=1, seed=7),
    )
    assert not np.array_equal(c.weights.layers[0].w, a.weights.layers[0].w)
    assert torch.get_num_threads() >= 1  # restored, not left at the config's value by force


def _same_weights(a, b) -> bool:
    return all(
        np.array_equal(la.w, lb.w) and np.array_equal(la.r, lb.r) and np.array_equal(la.b, lb.b)
        for la, lb in zip(a.weights.layers, b.weights.layers, strict=True)
    ) and np.array_equal(a.weights.dense_w, b.weights.dense_w)


def test_training_does_not_depend_on_the_order_of_the_demonstrations():
    data = _toy(8, 2)
    groups = [f"g{k}" for k in range(8)]
    # Dropout on, so the seeded masks are part of what must repeat.
    cfg = TrainConfig.small(sizes=(8,), dropouts=(0.2,), epochs=3, tbptt_steps=20)
    a = train_intent(data, ("stand", "wave", "grab"), groups, cfg)
    perm = [5, 2, 7, 0, 3, 6, 1, 4]
    b = train_intent(
        [data[i] for i in perm], ("stand", "wave", "grab"), [groups[i] for i in perm], cfg
    )
    assert _same_weights(a, b)
    assert np.array_equal(a.mean, b.mean) and np.array_equal(a.std, b.std)
    assert [e.train_loss for e in a.history.epochs] == [e.train_loss for e in b.history.epochs]
    assert {groups[i] for i in a.val_indices} == {groups[perm[i]] for i in b.val_indices}


def test_seeded_setup_restores_torch_and_leaves_the_callers_rng_alone():
    threads, deterministic = torch.get_num_threads(), torch.are_deterministic_algorithms_enabled()
    torch.manual_seed(123)
    expected = torch.rand(3)
    torch.manual_seed(123)
    with seeded(5, threads=1):
        assert torch.get_num_threads() == 1
        assert torch.are_deterministic_algorithms_enabled()
        assert torch.get_default_dtype() == torch.float32
        inside = torch.rand(3)
    assert torch.equal(torch.rand(3), expected)  # the caller's stream went on untouched
    with seeded(5):
        assert torch.get_num_threads() == DEFAULT_THREADS == 1
        assert torch.equal(torch.rand(3), inside)  # the seed alone decides
    assert torch.get_num_threads() == threads
    assert torch.are_deterministic_algorithms_enabled() == deterministic
    with pytest.raises(ValueError), seeded(0, threads=0):
        pass
    assert reproducibility_note(1) is None
    note = reproducibility_note(2)
    assert note is not None and "not bit-identical" in note


def test_learning_rate_decays_after_epochs_without_improvement():
    data = _toy(8, 1)
    groups = [f"g{k}" for k in range(8)]
    cfg = TrainConfig.small(
        sizes=(8,), dropouts=(0.0,), epochs=40, patience=6, lr=0.05, lr_patience=2
    )
    h = train_intent(data, ("a", "b", "c"), groups, cfg).history
    expected, best, since = 0.05, float("inf"), 0
    for e in h.epochs:  # the rule, epoch by epoch: halve after every 2 without a better loss
        assert e.lr == expected, e
        assert e.val_loss is not None
        if e.val_loss < best:
            best, since = e.val_loss, 0
        else:
            since += 1
            if since % 2 == 0:
                expected *= 0.5
    assert min(e.lr for e in h.epochs) < 0.05  # it did decay
    flat = train_intent(
        data,
        ("a", "b", "c"),
        groups,
        TrainConfig.small(sizes=(8,), dropouts=(0.0,), epochs=10, lr=0.05, lr_decay=1.0),
    ).history
    assert {e.lr for e in flat.epochs} == {0.05}


def test_without_validation_the_training_loss_is_monitored():
    data = _toy(6, 3)
    # Dropout and a constant, high rate: the training loss stops improving soon.
    cfg = TrainConfig.small(
        sizes=(8,),
        dropouts=(0.3,),
        epochs=200,
        patience=2,
        lr=0.05,
        lr_decay=1.0,
        val_fraction=0.0,
    )
    t = train_intent(data, ("a", "b", "c"), [f"g{k}" for k in range(6)], cfg)
    h = t.history
    assert t.val_indices == () and all(e.val_loss is None for e in h.epochs)
    assert h.stopped_early and len(h.epochs) - h.best_epoch == 2
    assert h.best_epoch == min(h.epochs, key=lambda e: e.train_loss).epoch


def test_early_stopping_keeps_the_best_epoch():
    data = _toy(8, 1)
    cfg = TrainConfig.small(sizes=(8,), dropouts=(0.0,), epochs=200, patience=2, lr=0.05)
    t = train_intent(data, ("a", "b", "c"), [f"g{k}" for k in range(8)], cfg)
    h = t.history
    assert h.stopped_early and len(h.epochs) < 200
    assert len(h.epochs) - h.best_epoch == 2
    best = min(h.epochs, key=lambda e: e.val_loss)
    assert best.epoch == h.best_epoch
    vx = [data[i] for i in t.val_indices]
    from hrc.learn.sequences import normalise  # noqa: PLC0415

    loss, _ = _evaluate(t.net, [normalise(x, t.mean, t.std) for x, _ in vx], [y for _, y in vx], 4)
    assert loss == pytest.approx(best.val_loss, rel=1e-5)  # the weights kept are the best's


def test_bad_config_and_data_are_config_errors():
    for kw in (
        {"sizes": ()},
        {"lr": 0.0},
        {"dropouts": (0.2,)},
        {"val_fraction": 1.0},
        {"epochs": 0},
        {"device": "tpu"},
        {"threshold": 1.0},
        {"lr_decay": 0.0},
        {"lr_decay": 1.5},
        {"lr_patience": 0},
        {"threads": 0},
    ):
        with pytest.raises(ConfigError):
            TrainConfig(**kw)
    x = np.zeros((5, N_FEATURES), np.float32)
    with pytest.raises(ConfigError, match="label index"):
        train_intent([(x, np.full(5, 3))], ("a", "b"), ["g"], TrainConfig.small(epochs=1))
    with pytest.raises(ConfigError, match="do not fit"):
        train_intent([(x, np.zeros(4, np.int64))], ("a", "b"), ["g"], TrainConfig.small())
    with pytest.raises(ConfigError, match="group"):
        train_intent([(x, np.zeros(5, np.int64))], ("a", "b"), [], TrainConfig.small())


def test_progress_bar_lines():
    out = io.StringIO()
    bar = ProgressBar(12, out, width=10)
    bar.start_epoch(3, 4)
    for _ in range(4):
        bar.update(0.5)
    bar.end_epoch(EpochRecord(3, 0.5, 0.25, 0.9, 0.95, 1.25), best=True)
    assert out.getvalue() == (
        "epoch  3/12 [##########] loss 0.5000 val 0.2500 val acc 0.950 1.2s *\n"
    )
