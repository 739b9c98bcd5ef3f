"""The robot daemon's start-up validation: ``hrc-robot check-config`` == ``run``'s checks.

``check_robot_file(path)`` loads the file and returns every problem found
(``hrc.ops.problems.Problem``); ``validate_robot(cfg, path)`` is the part after
loading, on the effective configuration (``run`` applies its command-line
overrides first). Both commands call them before anything starts, and they
build what the daemon builds with the daemon's own functions
(``hrc.robot.startup``, ``hrc.security``), so the two cannot disagree.
"""

from __future__ import annotations

from collections.abc import Callable, Collection
from typing import Final

from hrc.errors import ConfigError
from hrc.ops.config_load import apply_overrides, load_collecting
from hrc.ops.problems import Problem, from_error
from hrc.ops.startup_checks import (
    address_problem,
    dashboard_problem,
    security_problems,
    tap_problems,
    writable_problem,
)
from hrc.robot.config import RobotConfig, resolve_robot_config

REFERENCE: Final[str] = "docs/configuration-robot.md"
_MODEL_FIX: Final[str] = (
    "name an intent model (.onnx with hrc metadata, from hrc-robot train-intent),"
    " or bundled:intent.onnx"
)
_RESPONSE_FIX: Final[str] = (
    "refit it from demonstrations inside the xArm 6 limits (hrc-robot train-promp),"
    ' or name another response ("" for none)'
)


def _missing_fix(key: str) -> str:
    """How to fix a file ``key`` names that does not exist."""
    if key == "intent.model":
        return _MODEL_FIX
    if key == "intent.grammar":
        return 'name an existing grammar (.pcfg), or grammar = "" for the bundled one'
    return (
        "name an existing ProMP file or task folder (relative paths start at this file's"
        ' folder), a shipped one (bundled:wave.promp, task:NAME), or "" for none'
    )


def _model_problems(cfg: RobotConfig, file: str, skip: Collection[str]) -> list[Problem]:
    """Problems of ``[intent]``: the model, and the decoder built over its classes."""
    from hrc.gep import load_grammar  # noqa: PLC0415
    from hrc.robot.intent.onnx_model import IntentModel  # noqa: PLC0415
    from hrc.robot.startup import intent_decoder  # noqa: PLC0415

    out: list[Problem] = []
    spec = None
    if "intent.model" not in skip:
        try:
            spec = IntentModel.load(cfg.intent.model).spec
        except ConfigError as exc:
            out.append(from_error(exc, file, "intent.model", _MODEL_FIX))
    ic = cfg.intent
    key = "intent.grammar" if ic.decoder == "gep" else "intent.decoder"
    fix = (
        "correct the grammar (hrc-robot gep-parse --grammar FILE shows where), or"
        ' grammar = "" for the bundled one'
        if ic.decoder == "gep"
        else ""
    )
    try:
        if spec is not None:
            intent_decoder(cfg, spec)  # what the daemon builds, over the model's classes
        elif ic.decoder == "gep" and ic.grammar and key not in skip:
            load_grammar(ic.grammar)  # no model to map its classes: it must parse at least
    except (ConfigError, ValueError) as exc:
        err = exc if isinstance(exc, ConfigError) else ConfigError(str(exc))
        out.append(from_error(err, file, key, fix))
    return out


def _response_problems(cfg: RobotConfig, file: str, skip: Collection[str]) -> list[Problem]:
    from hrc.robot.promp import ProMP  # noqa: PLC0415
    from hrc.robot.servo.process import ServoProcessConfig  # noqa: PLC0415
    from hrc.robot.startup import check_response, load_response  # noqa: PLC0415

    out: list[Problem] = []
    dt = cfg.servo.period_ms / 1e3
    limits = ServoProcessConfig().limits  # the servo process's limiter
    for gesture, path in cfg.responses.paths().items():
        key = f"responses.{gesture}"
        if key in skip:
            continue
        try:
            response = load_response(path)
            if isinstance(response, ProMP):
                try:
                    check_response(response, dt, limits)
                except ConfigError as exc:
                    raise ConfigError(exc.problem, source=path, key=exc.key) from None
        except ConfigError as exc:
            out.append(from_error(exc, file, key, _RESPONSE_FIX))
    return out


def validate_robot(
    cfg: RobotConfig, path: str, *, skip: Collection[str] = ()
) -> list[Problem]:
    """Every problem ``hrc-robot run`` would stop at with ``cfg`` (read from
    ``path``); ``skip``: keys already reported (by the loader)."""
    out = security_problems(cfg.security, path, "hrc-robot")
    bind = address_problem(cfg.network.bind_host, path, "network.bind_host")
    if bind is not None:
        out.append(bind)
    out += _model_problems(cfg, path, skip)
    out += _response_problems(cfg, path, skip)
    if cfg.explain.log and "explain.log" not in skip:
        bad = writable_problem(cfg.explain.log, path, "explain.log")
        if bad is not None:
            out.append(bad)
    out += tap_problems(cfg.taps, path)
    dash = dashboard_problem(cfg.dashboard.enabled, cfg.dashboard.bind, path)
    if dash is not None:
        out.append(dash)
    return [p for p in out if p.key not in skip]


def check_robot_file(
    path: str, adjust: Callable[[RobotConfig], RobotConfig] | None = None
) -> tuple[RobotConfig | None, list[Problem]]:
    """``(effective config, problems)`` of the robot config file ``path``.

    ``adjust`` applies ``run``'s command-line overrides before the start-up
    checks. The config is None when the file cannot be built at all.
    """
    cfg, problems = load_collecting(path, RobotConfig, reference=REFERENCE)
    if cfg is None:
        return None, problems
    found: list[ConfigError] = []
    cfg = resolve_robot_config(cfg, path, found)
    problems += [from_error(e, path, e.key, _missing_fix(e.key)) for e in found]
    effective, refused = apply_overrides(cfg, adjust, path, REFERENCE)
    if refused is not None:
        return effective, [*problems, refused]
    skip = {p.key for p in problems}
    return effective, problems + validate_robot(effective, path, skip=skip)


__all__ = ["REFERENCE", "check_robot_file", "validate_robot"]
