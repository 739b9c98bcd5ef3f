"""Figures of demonstrations and ProMPs (matplotlib, optional: a clear error without it).

Nothing here is needed to record, label from the command line or train; only
``hrc-robot label --interactive`` and ``hrc-robot plot-promp`` draw.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Final

import numpy as np
import numpy.typing as npt

from hrc.demos.format import ROBOT_COLUMNS, Demonstration
from hrc.demos.onset import Suggestion, hand_deviation_mm
from hrc.errors import ConfigError
from hrc.fingers import FINGERS
from hrc.robot.promp import DT, ProMP

FloatArray = npt.NDArray[np.float64]
#: Backends that draw into files only: a figure cannot be shown on them.
FILE_BACKENDS: Final = frozenset({"agg", "pdf", "svg", "ps", "cairo", "pgf", "template"})


def pyplot(*, interactive: bool) -> Any:
    """``matplotlib.pyplot``, or ConfigError saying why it cannot be used.

    For files the Agg backend is chosen (no display needed). ``interactive``
    needs a display, or an explicit ``MPLBACKEND`` (tests set ``Agg``).
    """
    try:
        import matplotlib  # noqa: PLC0415 - optional dependency
    except ImportError:
        raise ConfigError(
            "matplotlib is not installed (pip install matplotlib): needed to draw figures"
        ) from None
    if not interactive:
        matplotlib.use("Agg")
    elif (
        not os.environ.get("MPLBACKEND")
        and sys.platform.startswith("linux")
        and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    ):
        raise ConfigError(
            "no display for --interactive (DISPLAY is not set): label with --start/--end, "
            "or set MPLBACKEND=Agg and look at the --plot file"
        )
    import matplotlib.pyplot as plt  # noqa: PLC0415

    return plt


def can_show(plt: Any) -> bool:
    return str(plt.get_backend()).lower() not in FILE_BACKENDS


def demo_figure(plt: Any, demo: Demonstration, suggestion: Suggestion | None) -> Any:
    """Pressures, hand excursion and the arm's joints against human.csv row number."""
    rows = np.arange(len(demo.human_t_s))
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(11, 7))
    for k, name in enumerate(FINGERS):
        axes[0].plot(rows, demo.pressures[:, k], label=name, linewidth=0.8)
    axes[0].set_ylabel("pressure (0..255)")
    axes[0].legend(loc="upper right", fontsize="small", ncol=5)
    axes[1].plot(rows, hand_deviation_mm(demo), color="k", linewidth=0.8)
    axes[1].set_ylabel("hand from rest (mm)")
    # The arm on the human rows' axis: its samples interpolated at each row's time.
    for j, name in enumerate(ROBOT_COLUMNS[:6]):
        q = np.interp(demo.human_t_s, demo.robot_t_s, demo.robot_q[:, j])
        axes[2].plot(rows, q - q[0], label=name, linewidth=0.8)
    axes[2].set_ylabel("joint - start (rad)")
    axes[2].set_xlabel("human.csv row (0 = first data row)")
    axes[2].legend(loc="upper right", fontsize="small", ncol=6)
    if suggestion is not None:
        for ax in axes:
            ax.axvspan(suggestion.start, suggestion.end, color="tab:orange", alpha=0.15)
    fig.suptitle(f"{demo.path or 'demonstration'}: {demo.gesture}")
    fig.tight_layout()
    return fig


def promp_figure(
    plt: Any, model: ProMP, segments: Sequence[FloatArray] = (), dt: float = DT
) -> Any:
    """Mean +- 2 std per dim over time, with demonstration segments (each stretched to the
    model's duration: the ProMP is fitted on each demo's own phase)."""
    mean = model.mean_trajectory(dt=dt)
    std = model.std_trajectory(dt=dt)
    t = np.arange(len(mean)) * dt
    fig, axes = plt.subplots(model.dims, 1, sharex=True, figsize=(9, 1.6 * model.dims))
    for d, ax in enumerate(np.atleast_1d(axes)):
        for seg in segments:
            ax.plot(np.linspace(0.0, t[-1], len(seg)), seg[:, d], color="0.6", linewidth=0.6)
        ax.fill_between(t, mean[:, d] - 2 * std[:, d], mean[:, d] + 2 * std[:, d], alpha=0.3)
        ax.plot(t, mean[:, d], color="tab:blue")
        ax.set_ylabel(model.names[d])
    np.atleast_1d(axes)[-1].set_xlabel("time (s); demonstrations stretched to the mean duration")
    fig.suptitle(f"ProMP: mean +- 2 std, {len(segments)} demonstrations")
    fig.tight_layout()
    return fig


def save(fig: Any, path: str | Path) -> Path:
    p = Path(path)
    try:
        fig.savefig(p, dpi=110)
    except (OSError, ValueError) as exc:
        raise ConfigError(f"cannot write the figure ({exc})", source=str(p)) from exc
    return p
