"""The whole system on loopback, with a fault relay between the daemons.

``LoopbackSystem`` runs the human daemon (emulated glove on a pty + simulated
hand), optionally a ``FaultRelay``, and the robot daemon (bundled intent model
and ProMPs, sim arm in its servo process) in one event loop, and can restart
either daemon on the same port: what the fault tests, ``hrc-robot soak`` and
``hrc-robot bench load`` drive.
"""

from __future__ import annotations

import asyncio
import socket
from collections.abc import Callable
from dataclasses import dataclass, field

from hrc.faults.model import FaultSpec
from hrc.faults.relay import FaultRelay
from hrc.human.config import HumanConfig, NetworkConfig, SimGloveConfig
from hrc.human.daemon import HumanDaemon
from hrc.mocap.config import OcclusionConfig, SimMocapConfig
from hrc.mocap.sim import GestureSchedule, Segment
from hrc.models import INTENT, RESPONSES, bundled
from hrc.robot.config import (
    IntentConfig,
    ResponsesConfig,
    RobotConfig,
    RobotNetworkConfig,
    SimArmConfig,
)
from hrc.robot.daemon import RobotDaemon

START_TIMEOUT_S = 60.0
STOP_TIMEOUT_S = 30.0


def free_udp_port(host: str = "127.0.0.1") -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def stand_schedule(seconds: float = 3600.0, seed: int = 0) -> GestureSchedule:
    """A person who only stands (any trigger is a false one)."""
    return GestureSchedule((Segment("stand", 0.0, seconds, speed=0.3, amplitude=4.0),), seed)


def gesture_schedule(gesture: str, lead_s: float, seconds: float, seed: int = 0) -> GestureSchedule:
    """Stand ``lead_s``, then ``gesture`` for ``seconds``, then stand for a long time."""
    kw: dict[str, object] = {
        "wave": {"speed": 2.0, "amplitude": 90.0},
        "grab": {"speed": 1.0, "amplitude": 1.0, "target_mm": (150.0, 80.0)},
    }[gesture]  # type: ignore[assignment]
    segs = (
        Segment("stand", 0.0, lead_s, speed=0.3, amplitude=4.0),
        Segment(gesture, lead_s, seconds, **kw),  # type: ignore[arg-type]
        Segment("stand", lead_s + seconds, 3600.0, speed=0.3, amplitude=4.0),
    )
    return GestureSchedule(segs, seed)


def robot_config(
    human: tuple[str, int],
    bind_port: int = 0,
    *,
    responses: bool = True,
    stale_ms: float = 100.0,
    lease_ms: int = 3000,
) -> RobotConfig:
    """The bundled intent model (and ProMPs, with ``responses``) on the sim arm."""
    return RobotConfig(
        intent=IntentConfig(model=str(bundled(INTENT))),
        network=RobotNetworkConfig(
            human_host=human[0],
            human_port=human[1],
            bind_port=bind_port,
            stale_ms=stale_ms,
            lease_ms=lease_ms,
        ),
        responses=(
            ResponsesConfig(**{g: str(bundled(f)) for g, f in RESPONSES.items()})
            if responses
            else ResponsesConfig()
        ),
        arm=SimArmConfig(),
    )


@dataclass
class SystemConfig:
    schedule: GestureSchedule = field(default_factory=stand_schedule)
    #: Faults human -> robot and robot -> human; both None = no relay at all.
    down: FaultSpec | None = None
    up: FaultSpec | None = None
    seed: int = 0
    glove_period_s: float = 0.0115
    occlusion_rate_hz: float = 0.5
    stale_ms: float = 100.0
    lease_ms: int = 3000
    human_lease_s: float = 3.0
    responses: bool = True
    capture_path: str = ""


class LoopbackSystem:
    """``async with LoopbackSystem(SystemConfig(...)) as sysm:`` (all on 127.0.0.1)."""

    def __init__(self, config: SystemConfig | None = None) -> None:
        self.config = config or SystemConfig()
        self.human_port = free_udp_port()
        self.robot_port = free_udp_port()
        self.human: HumanDaemon | None = None
        self.robot: RobotDaemon | None = None
        self.relay: FaultRelay | None = None
        self._human_task: asyncio.Task[None] | None = None
        self._robot_task: asyncio.Task[None] | None = None
        self.human_starts = 0
        self.robot_starts = 0

    # -- configurations ---------------------------------------------------------------

    def human_config(self) -> HumanConfig:
        c = self.config
        return HumanConfig(
            glove=SimGloveConfig(seed=c.seed, period_s=c.glove_period_s),
            mocap=SimMocapConfig(seed=c.seed, occlusion_rate_hz=c.occlusion_rate_hz),
            occlusion=OcclusionConfig(),
            network=NetworkConfig(
                bind_host="127.0.0.1", bind_port=self.human_port, lease_s=c.human_lease_s
            ),
        )

    def robot_config(self) -> RobotConfig:
        c = self.config
        target = self.relay.address if self.relay is not None else ("127.0.0.1", self.human_port)
        return robot_config(
            target,
            self.robot_port,
            responses=c.responses,
            stale_ms=c.stale_ms,
            lease_ms=c.lease_ms,
        )

    # -- the parts ----------------------------------------------------------------------

    async def start_human(self) -> HumanDaemon:
        hd = HumanDaemon(
            self.human_config(),
            schedule=self.config.schedule,
            capture_path=self.config.capture_path or None,
        )
        self._human_task = asyncio.create_task(hd.run(), name="hrc-human")
        await _ready(hd.ready, self._human_task, "human daemon")
        self.human, self.human_starts = hd, self.human_starts + 1
        return hd

    async def stop_human(self) -> None:
        if self.human is not None and self._human_task is not None:
            self.human.stop()
            await asyncio.wait_for(self._human_task, STOP_TIMEOUT_S)
        self.human, self._human_task = None, None

    async def start_robot(self) -> RobotDaemon:
        rd = RobotDaemon(self.robot_config())
        self._robot_task = asyncio.create_task(rd.run(), name="hrc-robot")
        await _ready(rd.ready, self._robot_task, "robot daemon")
        self.robot, self.robot_starts = rd, self.robot_starts + 1
        return rd

    async def stop_robot(self) -> None:
        if self.robot is not None and self._robot_task is not None:
            self.robot.stop()
            await asyncio.wait_for(self._robot_task, STOP_TIMEOUT_S)
        self.robot, self._robot_task = None, None

    async def restart_human(self) -> HumanDaemon:
        """A new human session on the same port (what a crash + systemd restart does)."""
        await self.stop_human()
        return await self.start_human()

    async def restart_robot(self) -> RobotDaemon:
        """The robot daemon again on its fixed bind port (it must subscribe again)."""
        await self.stop_robot()
        return await self.start_robot()

    async def start(self) -> None:
        c = self.config
        await self.start_human()
        if c.down is not None or c.up is not None:
            self.relay = FaultRelay(
                ("127.0.0.1", self.human_port), down=c.down, up=c.up, seed=c.seed
            )
            await self.relay.start()
        await self.start_robot()

    async def stop(self) -> None:
        try:
            await self.stop_human()
        finally:
            try:
                await self.stop_robot()
            finally:
                if self.relay is not None:
                    self.relay.close()

    async def __aenter__(self) -> LoopbackSystem:
        try:
            await self.start()
        except BaseException:
            await self.stop()
            raise
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()


async def _ready(ready: asyncio.Event, task: asyncio.Task[None], what: str) -> None:
    """Wait for ``ready``; a task that dies first raises its own error, not a timeout."""
    waiter = asyncio.ensure_future(ready.wait())
    done, _ = await asyncio.wait(
        {waiter, task}, timeout=START_TIMEOUT_S, return_when=asyncio.FIRST_COMPLETED
    )
    if waiter not in done:
        waiter.cancel()
        if task in done:
            task.result()  # raises the start-up error
            raise RuntimeError(f"{what} ended before it was ready")
        task.cancel()
        raise TimeoutError(f"{what} not ready within {START_TIMEOUT_S:g} s")


async def wait_for(
    cond: Callable[[], bool], timeout_s: float, what: str, poll_s: float = 0.02
) -> float:
    """Poll ``cond()`` until true; returns the seconds it took, raises TimeoutError."""
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    while not cond():
        if loop.time() - t0 > timeout_s:
            raise TimeoutError(f"{what}: not within {timeout_s:g} s")
        await asyncio.sleep(poll_s)
    return loop.time() - t0
