"""Operations: systemd notification, supervision, status answering, host checks,
and the start-up validation check-config and run share (``validate_robot``,
``validate_human``: every ``problems.Problem``, exit 78).

Kept import-light on purpose: the daemons import ``hrc.ops.sdnotify`` and
friends directly, and nothing here imports a daemon (no cycles).
"""
