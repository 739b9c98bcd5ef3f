"""A zenoh bridge (``--zenoh ENDPOINT``; the ``zenoh`` extra, eclipse-zenoh).

Republishes what a daemon sees on zenoh, so that several robot daemons,
dashboards and recorders share one human stream beyond one UDP link:

* ``<prefix>/<session>/frame``: each FRAME datagram, its bytes unchanged
  (protocol/SPEC.md section 3; ``<session>`` the session id in 8 hex digits),
  encoding ``application/octet-stream``;
* ``<prefix>/<name>/decision`` and ``<prefix>/<name>/explanation``: JSON
  (:mod:`hrc.taps.records`), encoding ``application/json``.

Publishing happens on the tap's writer thread with zenoh's drop congestion
control: a slow subscriber loses samples, never the daemon's time. The servo
path never touches zenoh. :func:`open_session` and :func:`subscribe` are the
other end (tests, dashboards). docs/ecosystem.md maps the keys onto ROS 2.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from typing import Any

import zenoh

from hrc.errors import TransportError
from hrc.taps.base import DecisionEvent, TapContext, ThreadedTap, as_mapping
from hrc.taps.config import TapsConfig, check_endpoint
from hrc.taps.records import decision_message, dumps
from hrc.wire import FrameDatagram
from hrc.wire.observe import decode_body


def session_config(
    *,
    mode: str = "peer",
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    scouting: bool = False,
) -> zenoh.Config:
    """A zenoh configuration: explicit endpoints; multicast scouting only if asked."""
    for ep in (*connect, *listen):
        check_endpoint(ep)
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps(mode))
    c.insert_json5("connect/endpoints", json.dumps(list(connect)))
    c.insert_json5("listen/endpoints", json.dumps(list(listen)))
    c.insert_json5("scouting/multicast/enabled", json.dumps(scouting))
    if not scouting:
        c.insert_json5("scouting/gossip/enabled", "false")
    return c


def open_session(config: zenoh.Config) -> zenoh.Session:
    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:
        raise TransportError(f"zenoh: cannot open a session: {exc}") from exc


def frame_key(prefix: str, session_id: int) -> str:
    return f"{prefix}/{session_id:08x}/frame"


def subscribe(
    session: zenoh.Session, key_expr: str, on_sample: Callable[[str, bytes], None]
) -> zenoh.Subscriber[None]:
    """Call ``on_sample(key, payload)`` for each sample on ``key_expr`` (zenoh's thread)."""

    def handler(sample: zenoh.Sample) -> None:
        on_sample(str(sample.key_expr), sample.payload.to_bytes())

    return session.declare_subscriber(key_expr, handler)


class ZenohTap(ThreadedTap):
    """The daemon's FRAMEs, decisions and explanations on zenoh."""

    name = "zenoh"

    def __init__(self, ctx: TapContext, cfg: TapsConfig, *, maxsize: int) -> None:
        super().__init__(maxsize=maxsize)
        self.ctx = ctx
        self.prefix = cfg.zenoh_prefix
        self.frames = cfg.zenoh_frames
        self.lossless = cfg.zenoh_lossless
        self.session = open_session(
            session_config(
                mode=cfg.zenoh_mode,
                connect=cfg.zenoh_connect,
                listen=cfg.zenoh_listen,
                scouting=cfg.zenoh_scouting,
            )
        )
        self._pubs: dict[str, zenoh.Publisher] = {}
        self.start()

    def _publisher(self, key: str, encoding: zenoh.Encoding) -> zenoh.Publisher:
        pub = self._pubs.get(key)
        if pub is None:
            pub = self.session.declare_publisher(
                key,
                encoding=encoding,
                # DROP loses samples silently inside zenoh; BLOCK only holds this
                # writer thread, whose bounded queue then counts what it drops.
                congestion_control=(
                    zenoh.CongestionControl.BLOCK
                    if self.lossless
                    else zenoh.CongestionControl.DROP
                ),
                express=True,
            )
            self._pubs[key] = pub
        return pub

    def handle(self, kind: str, t_ns: int, payload: Any) -> None:
        json_enc = zenoh.Encoding.APPLICATION_JSON
        who = f"{self.prefix}/{self.ctx.who}"
        if kind == "frame" and self.frames:
            f = decode_body(payload)  # the daemon verified it; republished unchanged
            if not isinstance(f, FrameDatagram):
                return
            key = frame_key(self.prefix, f.session_id)
            self._publisher(key, zenoh.Encoding.APPLICATION_OCTET_STREAM).put(payload)
        elif kind == "decision":
            d: DecisionEvent = payload
            msg = decision_message(d.t_s, d.gesture, d.reason, self.ctx.classes, d.probs)
            self._publisher(f"{who}/decision", json_enc).put(dumps({"t_ns": t_ns, **msg}))
        elif kind == "explanation":
            self._publisher(f"{who}/explanation", json_enc).put(dumps(as_mapping(payload)))

    def finish(self) -> None:
        for pub in self._pubs.values():
            pub.undeclare()  # type: ignore[no-untyped-call]
        self._pubs.clear()
        self.session.close()  # type: ignore[no-untyped-call]
