"""The human-side daemon (``hrc-human run``): glove + mocap -> FRAME datagrams.

``config`` (the TOML configuration), ``subscriptions`` (the sans-IO lease table
answering CONTROL datagrams) and ``status_client`` (``hrc-human status``) sit
beside the daemon itself; docs/human-daemon.md describes it and
docs/configuration-human.md lists every configuration key.
"""
