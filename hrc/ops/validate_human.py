"""The human daemon's start-up validation: ``hrc-human check-config`` == ``run``'s checks.

``check_human_file(path)`` loads the file and returns every problem found;
``validate_human(cfg, path)`` is the part after loading, on the effective
configuration (``run`` applies its command-line overrides first). Both
commands call them before anything starts.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Collection
from pathlib import Path
from typing import Final

from hrc.errors import ConfigError
from hrc.human.config import HumanConfig, path_fields, resolve_human_config
from hrc.mocap.config import ViconMocapConfig
from hrc.ops.config_load import apply_overrides, load_collecting
from hrc.ops.problems import Problem, from_error
from hrc.ops.startup_checks import (
    address_problem,
    dashboard_problem,
    import_error,
    security_problems,
    tap_problems,
    writable_problem,
)

REFERENCE: Final[str] = "docs/configuration-human.md"
_REPLAY_FIX: Final[str] = (
    "name an existing capture (pcap/pcapng), e.g. one recorded by hrc-human run --capture"
)


def _vicon_problem(cfg: HumanConfig, file: str) -> Problem | None:
    """The Vicon source loads its SDK at start and stops the daemon without it."""
    if not isinstance(cfg.mocap, ViconMocapConfig):
        return None
    from hrc.mocap.vicon import SDK_MODULE  # noqa: PLC0415

    why = import_error(SDK_MODULE)
    if not why:
        return None
    return Problem(
        file,
        "mocap.kind",
        f"vicon: the DataStream SDK's Python binding cannot be imported ({why})",
        "install Vicon's DataStream SDK and pip-install its vicon_dssdk folder into this"
        ' environment (docs/mocap.md), or kind = "sim" / "none"',
    )


def _capture_name_problems(cfg: HumanConfig, file: str) -> list[Problem]:
    """Captures are written in the format their names say; the daemon refuses a
    name it cannot honour at start (``.pcap`` holds one link type, and the
    session capture records several)."""
    from hrc.capture import LINKTYPE_USER0  # noqa: PLC0415
    from hrc.capture.open import format_for_path  # noqa: PLC0415
    from hrc.glove.config import SerialLinkConfig  # noqa: PLC0415
    from hrc.human.session_capture import SESSION_LINKTYPES  # noqa: PLC0415

    wanted: list[tuple[str, str, list[int], str]] = []
    if cfg.capture.path:
        wanted.append(
            ("capture.path", cfg.capture.path, list(SESSION_LINKTYPES), "FILE.pcapng")
        )
    if isinstance(cfg.glove, SerialLinkConfig) and cfg.glove.capture_path:
        wanted.append(
            ("glove.capture_path", cfg.glove.capture_path, [LINKTYPE_USER0], "FILE.pcap(ng)")
        )
    out = []
    for key, path, kinds, name in wanted:
        try:
            format_for_path(path, kinds)
        except ConfigError as exc:
            out.append(Problem(file, key, str(exc), f"name it {name}"))
    return out


def validate_human(
    cfg: HumanConfig, path: str, *, skip: Collection[str] = ()
) -> list[Problem]:
    """Every problem ``hrc-human run`` would stop at with ``cfg`` (read from
    ``path``); ``skip``: keys already reported (by the loader)."""
    out = security_problems(cfg.security, path, "hrc-human")
    bind = address_problem(cfg.network.bind_host, path, "network.bind_host")
    if bind is not None:
        out.append(bind)
    for key, value, reads in path_fields(cfg):
        # Replays were checked when the paths were resolved; taps come next.
        if reads or key.startswith("taps.") or key in skip:
            continue
        bad = writable_problem(value, path, key)
        if bad is not None:
            out.append(bad)
    out += tap_problems(cfg.taps, path)
    out += _capture_name_problems(cfg, path)
    for extra in (_vicon_problem(cfg, path), dashboard_problem(
        cfg.dashboard.enabled, cfg.dashboard.bind, path
    )):
        if extra is not None:
            out.append(extra)
    return [p for p in out if p.key not in skip]


def check_human_file(
    path: str, adjust: Callable[[HumanConfig], HumanConfig] | None = None
) -> tuple[HumanConfig | None, list[Problem]]:
    """``(effective config, problems)`` of the human config file ``path``.

    ``adjust`` applies ``run``'s command-line overrides before the start-up
    checks. The config is None when the file cannot be built at all.
    """
    cfg, problems = load_collecting(path, HumanConfig, reference=REFERENCE)
    if cfg is None:
        return None, problems
    found: list[ConfigError] = []
    written = {key: value for key, value, reads in path_fields(cfg) if not reads}
    cfg = resolve_human_config(cfg, path, found)
    for e in found:
        if e.key in written:  # a file to write: say why it cannot be, and how to fix it
            target = Path(path).resolve().parent / Path(os.path.expanduser(written[e.key]))
            bad = writable_problem(str(target), path, e.key)
            if bad is not None:
                problems.append(bad)
                continue
        problems.append(from_error(e, path, e.key, _REPLAY_FIX))
    effective, refused = apply_overrides(cfg, adjust, path, REFERENCE)
    if refused is not None:
        return effective, [*problems, refused]
    skip = {p.key for p in problems}
    return effective, problems + validate_human(effective, path, skip=skip)


__all__ = ["REFERENCE", "check_human_file", "validate_human"]
