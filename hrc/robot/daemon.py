"""The robot-side daemon: FRAMEs in, intent decided, responses on the servo process.

One asyncio loop: the UDP socket (subscription renewal and clock pings to the
human daemon, FRAMEs and CONTROL from it, each validated by ``FrameReceiver``),
one LSTM step per accepted FRAME, the decision policy, and the supervision of
the servo process, which owns the arm and runs each response on its own 250 Hz
deadlines. Stale input, a new human session, or a fault of the servo process
stop triggers; a dead servo process is never restarted behind the user's back.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
import socket
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hrc.dashboard.robot_feed import RobotFeed
from hrc.errors import ConfigError, TransportError
from hrc.glove.message import NOMINAL_PERIOD_S
from hrc.ops.liveness import ServoLiveness
from hrc.ops.sdnotify import Notifier
from hrc.ops.status_server import StatusServer
from hrc.plan.episode import PlanEpisode
from hrc.plan.planner import PlanStep
from hrc.robot.arm.base import Arm
from hrc.robot.arm.factory import arm_factory as factory_for
from hrc.robot.config import RobotConfig
from hrc.robot.explain import Explainer, ExplanationRecord, ExplanationSender, JsonLinesLog
from hrc.robot.intent.decision import Decision
from hrc.robot.intent.features import FeatureBuilder
from hrc.robot.intent.onnx_model import IntentModel
from hrc.robot.intent.trust import frame_trusted
from hrc.robot.promp import ProMP
from hrc.robot.receiver import AcceptedFrame, FrameReceiver
from hrc.robot.servo.loop import RunResult
from hrc.robot.servo.process import ServoProcess, ServoProcessConfig
from hrc.robot.startup import intent_decoder, load_response
from hrc.robot.subscription import SubscriptionClient
from hrc.robot.udp import StampedDatagrams
from hrc.security import load_security
from hrc.taps import CommandEvent, DecisionEvent, TapContext, config_metadata, open_taps
from hrc.wire import ControlDatagram

log = logging.getLogger("hrc.robot")


#: Socket receive buffer asked for: a burst (a host stall on either side, several
#: human streams) queues in the kernel instead of being dropped at the socket.
RCVBUF_BYTES = 4 << 20


def _grow_receive_buffer(transport: asyncio.DatagramTransport) -> None:
    sock = transport.get_extra_info("socket")
    if sock is None:
        return
    with contextlib.suppress(OSError):
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
    got = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    if got < RCVBUF_BYTES:  # Linux caps it at net.core.rmem_max (and reports double)
        log.info(
            "UDP receive buffer %d bytes (asked %d; raise net.core.rmem_max for more)",
            got,
            RCVBUF_BYTES,
        )


@dataclass
class RobotState:
    fault: str = ""
    running: bool = False
    decisions: list[Decision] = field(default_factory=list)
    #: (gesture, monotonic ns) of every response handed to the servo process.
    responses: list[tuple[str, int]] = field(default_factory=list)
    steps: int = 0


class RobotDaemon:
    """``hrc-robot run``."""

    def __init__(
        self, config: RobotConfig, *, arm_factory: Callable[[], Arm] | None = None
    ) -> None:
        self.config = config
        net = config.network
        self.human = (net.human_host, net.human_port)
        # [security]: nothing that fails the MAC or the replay window reaches the model.
        self.security = load_security(config.security)
        self.receiver = FrameReceiver(
            self.human,
            stale_ns=int(net.stale_ms * 1e6),
            trailer=self.security.trailer,
            replay=self.security.guard,
        )
        self.subscription = SubscriptionClient(lease_ms=net.lease_ms, trailer=self.security.trailer)
        self.model = IntentModel.load(config.intent.model)
        spec = self.model.spec
        self.features = FeatureBuilder(spec.mean_array(), spec.std_array())
        ic = config.intent
        # [intent] decoder: the threshold policy or the GEP decoder, one interface
        # (built as check-config builds it: hrc.robot.startup).
        self.policy = intent_decoder(config, spec)
        # Explanations (docs/explanations.md): records to a log and to listeners.
        ex = config.explain
        self.explainer = Explainer(spec.classes, max_pressure=spec.max_pressure, decoder=ic.decoder)
        self.explain_sender = ExplanationSender(
            session_id=self.subscription.session_id, trailer=self.security.trailer
        )
        self.explain_to = ex.addresses()
        self.explain_log = JsonLinesLog(ex.log) if ex.log else None
        self.responses: dict[str, ProMP | PlanEpisode] = {
            g: load_response(p) for g, p in config.responses.paths().items()
        }
        #: The planned response running now (task responses), and the arm's last
        #: reported pose (the next plan step starts there).
        self._episode: tuple[str, PlanEpisode] | None = None
        self._last_q: tuple[float, ...] = ()
        self._arm_factory = arm_factory or factory_for(config.arm)
        self.servo = self._new_servo()
        self.state = RobotState()
        self.ready = asyncio.Event()
        self._stopping = asyncio.Event()
        self._transport: asyncio.DatagramTransport | None = None
        self._results_seen = 0
        self._recoveries_seen = 0
        self._recover_requested = False
        self._arm_fault = False
        # Operations (docs/operations.md): systemd notification and `hrc-robot status`.
        self.notifier = Notifier.from_env()
        self.status_server = StatusServer(
            allow=(net.human_host, *net.status_allow),
            trailer=self.security.trailer,
            replay=self.security.guard,
        )
        self.liveness = ServoLiveness()

        # Dashboard (docs/dashboard.md): rows from the frame path, served by run().
        dc = config.dashboard
        self.dashboard: RobotFeed | None = (
            RobotFeed(self, history_s=dc.history_s, display_hz=dc.display_hz)
            if dc.enabled
            else None
        )
        self.dashboard_url = ""
        self.dashboard_server: Any = None  # hrc.dashboard.server.DashboardServer, once serving
        # [taps] (docs/ecosystem.md): MCAP / LSL / zenoh, each behind its own writer thread.
        self.taps = open_taps(
            config.taps,
            TapContext(
                role="robot",
                classes=tuple(spec.classes),
                command_rate_hz=1e3 / config.servo.period_ms,
                metadata=config_metadata(config, model={"path": config.intent.model}),
            ),
        )
        #: (servo process, gesture, rows) awaiting that process's result.
        self._tap_pending: list[tuple[ServoProcess, str, Any]] = []
        self._tap_stats: object = None

    def _new_servo(self) -> ServoProcess:
        period_ns = int(self.config.servo.period_ms * 1e6)
        return ServoProcess(
            self._arm_factory,
            ServoProcessConfig(period_ns=period_ns, realtime=self.config.servo.realtime),
        )

    # -- data path -----------------------------------------------------------------

    def _send(self, data: bytes) -> None:
        if self._transport is not None:
            self._transport.sendto(data, self.human)

    def _on_datagram(self, data: bytes, addr: tuple[str, int], recv_ns: int) -> None:
        if addr[:2] != self.human:  # FRAMEs from the human daemon go straight on
            reply = self.status_server.answer(data, addr, self.ops_status)
            if reply is not None:
                if reply and self._transport is not None:
                    self._transport.sendto(reply, addr)
                return
        got = self.receiver.receive(data, addr, recv_ns)
        if got is None:
            return
        if isinstance(got, ControlDatagram):
            self.subscription.handle(got, recv_ns)
            return
        self.taps.frame(recv_ns, data)
        self._on_frame(got)

    def _on_frame(self, acc: AcceptedFrame) -> None:
        if acc.new_session or (acc.lost_before > 0 and self._gap(acc)):
            # A new human session, or a gap the model did not see: start afresh.
            self.features.reset()
            self.model.reset()
            self.policy.reset()
        x = self.features.from_frame(acc.frame)
        probs = self.model.step(x)
        self.state.steps += 1
        f = acc.frame
        decision = self.policy.feed(
            f.t_glove_ns / 1e9,
            probs,
            response_running=self._busy(),
            trusted=frame_trusted(f.flags, f.marker_states),
        )
        self.explainer.observe(probs, acc.frame.pressures, self.policy)
        if self.dashboard is not None:
            self.dashboard.on_frame(acc, probs)
        if self.taps:
            self._tap_frame(acc, probs, decision)
        if decision is not None:
            self._explain(self.explainer.decision(decision, self.policy))
            self._trigger(decision)

    def _gap(self, acc: AcceptedFrame) -> bool:
        """Frames lost in a row for longer than the staleness bound: the LSTM's
        state no longer describes the hand."""
        return acc.lost_before * NOMINAL_PERIOD_S * 1e3 > self.config.network.stale_ms

    def _busy(self) -> bool:
        return self.state.running or bool(self.state.fault)

    def _trigger(self, decision: Decision) -> None:
        response = self.responses.get(decision.gesture)
        log.info(
            "decision %s at %.3f s (%s), probabilities %s",
            decision.gesture,
            decision.t_s,
            decision.reason,
            [round(float(p), 3) for p in decision.probs],
        )
        self.state.decisions.append(decision)
        n = len(self.state.decisions)
        if response is None:
            self._explain(
                self.explainer.action(
                    decision.t_s, decision.gesture, "none", f"decision #{n}: no response configured"
                )
            )
            return  # no response configured for this gesture: logged only
        if isinstance(response, PlanEpisode):
            step, traj = response.start(self._last_q or None)
            if traj is None:
                self._explain_step(decision.t_s, decision.gesture, step, f"decision #{n}")
                return
            self._episode = (decision.gesture, response)
            self._send_response(decision.gesture, traj, response.task.promps[step.action or ""])
            self._explain_step(decision.t_s, decision.gesture, step, f"decision #{n}")
            return
        dt = self.config.servo.period_ms / 1e3
        traj = np.ascontiguousarray(response.mean_trajectory(dt=dt))
        self._send_response(decision.gesture, traj, response)
        self._explain(
            self.explainer.action(
                decision.t_s,
                decision.gesture,
                f"{decision.gesture} response (ProMP mean, {len(traj)} steps, "
                f"{len(traj) * dt:.1f} s)",
                f"decision #{n}",
            )
        )

    def _send_response(self, gesture: str, traj: np.ndarray[Any, Any], promp: ProMP) -> None:
        traj = np.ascontiguousarray(traj)
        self.servo.send_trajectory(traj)
        if self.taps:
            self._tap_pending.append((self.servo, gesture, traj))
        if self.dashboard is not None:
            self.dashboard.on_trajectory(gesture, traj, promp)
        self.state.responses.append((gesture, time.monotonic_ns()))
        self.state.running = True

    def _explain_step(self, t_s: float, gesture: str, step: PlanStep, why: str) -> None:
        """A plan step as an explanation: the action chosen and why, or the end."""
        action = f"plan step {step.index}: {step.action or 'end'}"
        others = ", ".join(
            f"{c.action or 'end'} ({c.why})" for c in step.alternatives[:3] if c.why
        )
        reason = f"{why}: {step.reason}" + (f"; not {others}" if others else "")
        self._explain(self.explainer.action(t_s, gesture, action, reason))

    def _next_step(self, result: RunResult) -> bool:
        """After a plan action: plan and send the next one; False when the plan ended."""
        assert self._episode is not None
        gesture, episode = self._episode
        last = self.state.decisions[-1].t_s if self.state.decisions else 0.0
        if result.arm_error != 0 or result.stopped or not self._last_q:
            episode.abort()
            self._episode = None
            return False
        try:
            step, traj = episode.finished(self._last_q)
        except ConfigError as exc:  # an infeasible step: stop, say why
            log.error("plan for %s stopped: %s", gesture, exc)
            episode.abort()
            self._episode = None
            return False
        self._explain_step(last, gesture, step, "plan")
        if traj is None:
            self._episode = None
            return False
        self._send_response(gesture, traj, episode.task.promps[step.action or ""])
        return True

    def _tap_frame(self, acc: AcceptedFrame, probs: Any, decision: Decision | None) -> None:
        self.taps.intent(acc.recv_ns, probs)
        if decision is not None:
            p = tuple(float(x) for x in decision.probs)
            ev = DecisionEvent(decision.t_s, decision.gesture, decision.reason, p)
            self.taps.decision(acc.recv_ns, ev)

    def _tap_servo(self) -> None:
        """New servo statistics and finished runs to the taps (what the servo process
        already reports: no extra IPC)."""
        now = time.monotonic_ns()
        if self.servo.last_stats is not self._tap_stats:
            self._tap_stats = self.servo.last_stats
            self.taps.servo_stats(now, self.servo.last_stats)
        # A restarted servo process never reports its predecessor's runs.
        self._tap_pending = [p for p in self._tap_pending if p[0] is self.servo]
        for result in self.servo.results[self._results_seen :]:
            if not self._tap_pending:
                break
            _, gesture, rows = self._tap_pending.pop(0)
            ev = CommandEvent(
                gesture,
                rows,
                period_ns=int(self.config.servo.period_ms * 1e6),
                rows_sent=result.rows_sent,
                approach_ticks=result.approach_ticks,
                t0_ns=result.t0_ns,
                skipped_ticks=result.skipped_ticks,
                stopped=result.stopped,
                arm_error=result.arm_error,
                duration_ns=result.duration_ns,
            )
            self.taps.command(now, ev)

    def _explain(self, record: ExplanationRecord) -> None:
        """To the JSON-lines log, every ``[explain] send_to`` listener, the dashboard."""
        self.taps.explanation(time.monotonic_ns(), record)
        if self.dashboard is not None:
            self.dashboard.on_explain(record)
        if self.explain_log is not None:
            self.explain_log.write(record)
        if self.explain_to and self._transport is not None:
            data = self.explain_sender.datagram(record)
            for addr in self.explain_to:
                self._transport.sendto(data, addr)

    # -- life cycle ----------------------------------------------------------------

    def stop(self) -> None:
        self._stopping.set()

    def recover(self) -> None:
        """The operator's acknowledgement of a fault (SIGHUP, ``systemctl reload``):
        restart a dead servo process, or run the arm's recovery sequence."""
        self._recover_requested = True

    async def _recover(self) -> None:
        self._recover_requested = False
        fault = self.state.fault
        if not fault:
            log.info("recover: no fault")
            return
        if self.servo.process.is_alive() and self.servo.child_alive():
            log.warning("recover: %s: running the arm's recovery sequence", fault)
            self.servo.recover()
            return  # the answer arrives with the heartbeats (_supervise)
        log.warning("recover: %s: restarting the servo process", fault)
        await asyncio.to_thread(self.servo.close)
        self.servo = self._new_servo()
        self._results_seen = 0
        self._recoveries_seen = 0
        try:
            await asyncio.to_thread(self.servo.start)
        except (TransportError, TimeoutError) as exc:
            self.state.fault = f"servo process restart failed: {exc}"
            log.error("%s", self.state.fault)
            return
        self.state.fault, self._arm_fault = "", False
        log.warning("recover: servo process restarted; triggers allowed again")

    def status(self) -> dict[str, Any]:
        rc = self.receiver.counters
        best = self.subscription.clock.best
        return {
            "fault": self.state.fault,
            "stale": self.receiver.stale(time.monotonic_ns()),
            "running": self.state.running,
            "steps": self.state.steps,
            "decisions": len(self.state.decisions),
            "frames": rc["frames"],
            "dropped": {k: v for k, v in rc.items() if k.startswith("drop_")},
            "lost": rc["lost"],
            "clock_offset_ns": best.offset_ns if best else None,
            "rtt_ns": best.rtt_ns if best else None,
            "servo": self.servo.last_stats,
            "security": self.security.status(),
        }

    def ops_status(self) -> dict[str, Any]:
        """``status()`` and what supervision sees: ``hrc-robot status``, STATUS=."""
        st = self.status()
        age = time.monotonic() - self.servo.last_heartbeat if self.servo.last_heartbeat else -1.0
        return {
            "fault": st.pop("fault"),
            "arm_fault": self._arm_fault,
            "servo_alive": not self.liveness.reason,
            "servo_why": self.liveness.reason,
            "servo_heartbeat_age_s": round(age, 3),
            "watchdog_fed": self.notifier.counters["watchdog"],
            **st,
            # Every tap's events/written/dropped/errors, as in hrc-human status.
            **self.taps.counters(),
            "dashboard": self.dashboard_server.counters() if self.dashboard_server else {},
        }

    def _notify(self) -> None:
        """WATCHDOG=1 only while the servo path is alive (hrc.ops.liveness)."""
        was = self.liveness.reason
        why = self.liveness.update(
            time.monotonic(),
            process_alive=self.servo.process.is_alive(),
            heartbeat_fresh=self.servo.child_alive(),
            running=self.state.running,
            ticks=self.servo.last_stats.get("ticks"),
        )
        if why and not was and self.notifier.watchdog_s is not None:
            log.error("%s: withholding the systemd watchdog (it restarts the daemon)", why)
        self.notifier.tick(healthy=not why, status=self._status_line)

    def _status_line(self) -> str:
        st = self.status()
        servo = st["servo"].get("lateness_us", {}) if isinstance(st["servo"], dict) else {}
        line = (
            f"{st['frames']} frames, {st['decisions']} decisions,"
            f" {len(self.state.responses)} responses, servo p99 lateness"
            f" {servo.get('p99', float('nan')):.0f} us"
        )
        if self.security.insecure:
            line = "INSECURE (unauthenticated datagrams); " + line
        if self.liveness.reason:
            line = f"SERVO DOWN: {self.liveness.reason}; " + line
        if self.state.fault:
            line = f"FAULT: {self.state.fault} (systemctl reload = recover); " + line
        return line

    async def run(self) -> None:
        loop = asyncio.get_running_loop()
        net = self.config.network
        try:
            transport, _ = await loop.create_datagram_endpoint(
                lambda: StampedDatagrams(self._on_datagram),
                local_addr=(net.bind_host, net.bind_port),
            )
        except OSError as exc:
            raise TransportError(
                f"cannot bind UDP {net.bind_host}:{net.bind_port}: {exc.strerror or exc}"
            ) from exc
        self._transport = transport
        _grow_receive_buffer(transport)
        dash = await self._start_dashboard()
        await asyncio.to_thread(self.servo.start)
        removers = []
        if sys.platform != "win32":
            for sig, handler in (
                (signal.SIGINT, self.stop),
                (signal.SIGTERM, self.stop),
                (signal.SIGHUP, self.recover),
            ):
                with contextlib.suppress(RuntimeError, ValueError):
                    loop.add_signal_handler(sig, handler)
                    removers.append(sig)
        self.ready.set()
        host, port = transport.get_extra_info("sockname")[:2]
        log.info("hrc-robot on %s:%d (status: hrc-robot status --port %d)", host, port, port)
        if not self.security.insecure:
            log.info("datagrams authenticated: MAC key id %s", self.security.status()["key_id"])
        self.notifier.ready(f"listening on {host}:{port}")
        try:
            while not self._stopping.is_set():
                now = time.monotonic_ns()
                for data in self.subscription.due(now):
                    self._send(data)
                self.security.tick(now / 1e9)  # insecure: a WARNING at start, then every minute
                self._supervise()
                self._notify()
                if self._recover_requested:
                    await self._recover()
                with contextlib.suppress(asyncio.TimeoutError):
                    await asyncio.wait_for(self._stopping.wait(), 0.05)
        finally:
            self.notifier.stopping()
            for sig in removers:
                loop.remove_signal_handler(sig)
            self._send(self.subscription.unsubscribe())
            transport.close()
            if dash is not None:
                await dash.stop()
            if self.explain_log is not None:
                self.explain_log.close()
            await asyncio.to_thread(self.servo.close)
            await asyncio.to_thread(self.taps.close)

    async def _start_dashboard(self) -> Any:
        """The dashboard server (docs/dashboard.md), or None when ``[dashboard]`` is off."""
        if self.dashboard is None:
            return None
        from hrc.dashboard.server import DashboardServer  # noqa: PLC0415 (aiohttp: only if on)

        server = DashboardServer(self.dashboard, self.config.dashboard)
        try:
            self.dashboard_url = await server.start()
        except TransportError:
            if self._transport is not None:
                self._transport.close()
            raise
        self.dashboard_server = server
        log.info("hrc-robot dashboard on %s", self.dashboard_url)
        return server

    def _supervise(self) -> None:
        """Heartbeats both ways; a silent servo process is a fault until restarted,
        an arm error a fault until recovered."""
        if self.state.fault and not self._arm_fault:
            return  # the servo process is gone: nothing to hear from
        try:
            self.servo.heartbeat()
        except (OSError, EOFError):
            lost = "servo process gone"
        else:
            lost = ""
            if self.servo.last_heartbeat > 0 and not self.servo.child_alive():
                lost = "servo process missed its heartbeat"
            if not self.servo.process.is_alive():
                lost = "servo process exited"
        if lost:
            self.state.fault, self._arm_fault = lost, False
            self.state.running = False
            log.error("%s: refusing triggers until restarted (SIGHUP)", lost)
            return
        if self.taps:
            self._tap_servo()
        for result in self.servo.results[self._results_seen :]:
            self.state.running = False
            if result.final_q:
                self._last_q = result.final_q
            if self._episode is not None and self._next_step(result):
                continue  # the next action of a planned response is running
            last = self.state.decisions[-1] if self.state.decisions else None
            self._explain(
                self.explainer.done(
                    last.t_s if last else 0.0,
                    last.gesture if last else "",
                    f"arm error {result.arm_error}" if result.arm_error else "completed",
                )
            )
            if result.arm_error != 0:
                self.state.fault = f"arm error {result.arm_error}: {result.arm_message}"
                self._arm_fault = True
                log.error("%s: refusing triggers until recovered (SIGHUP)", self.state.fault)
        self._results_seen = len(self.servo.results)
        for code, message in self.servo.recoveries[self._recoveries_seen :]:
            if code == 0:
                log.warning("recover: the arm is back in servo mode; triggers allowed again")
                self.state.fault, self._arm_fault = "", False
            else:
                log.error("recover failed (code %s): %s", code, message)
        self._recoveries_seen = len(self.servo.recoveries)
