"""Operations: systemd notification, supervision, status answering, host checks.

Kept import-light on purpose: the daemons import ``hrc.ops.sdnotify`` and
friends directly, and nothing here imports a daemon (no cycles).
"""
