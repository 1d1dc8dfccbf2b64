"""Take a fleet of ArduPlane SITL instances off and hand each over loitering in GUIDED mode.

Per vehicle, over its SERIAL2 (TCP 5763 + 10 N), so that SERIAL1 stays free for the ground
station or the simulator's world/camera bridge, which then never wait behind us (a SITL
serial port serves one client at a time: ``libraries/AP_HAL_SITL/UARTDriver.cpp``):

1. :attr:`TakeoffStep.WAIT_GPS`: until the EKF uses GPS (``STATUSTEXT`` "... is using GPS"). Not
   skippable: ArduPlane arms without a position, but TAKEOFF mode holds the throttle at zero until
   position and home are valid (``ArduPlane/mode_takeoff.cpp``).
2. :attr:`TakeoffStep.SET_TAKEOFF`: ``MAV_CMD_DO_SET_MODE`` TAKEOFF (13).
3. :attr:`TakeoffStep.ARM`: ``MAV_CMD_COMPONENT_ARM_DISARM`` with the force code 21196; the
   pre-arm checks (gyros still settling right after GPS) would refuse a plain arm. TAKEOFF mode
   climbs on the home heading to ``TKOFF_ALT`` and loiters ``TKOFF_DIST`` ahead of home
   (:mod:`tools.ardupilot.homes` puts that point on the start point).
4. :attr:`TakeoffStep.CLIMB`: until 10 m below ``TKOFF_ALT``.
5. :attr:`TakeoffStep.REPOSITION`: ``MAV_CMD_DO_REPOSITION`` as ``COMMAND_INT`` (frame
   ``GLOBAL_RELATIVE_ALT_INT``) to the loiter point at the scenario altitude with the loiter
   radius (param 3), clockwise (param 4 = 0), and ``MAV_DO_REPOSITION_FLAGS_CHANGE_MODE``: without
   that flag ArduPlane accepts it only when already in GUIDED
   (``ArduPlane/GCS_MAVLink_Plane.cpp`` ``handle_command_int_do_reposition``). The plane switches
   to GUIDED and loiters there; a roll setpoint stream later overrides that loiter for 3 s per
   setpoint (``ArduPlane/mode_guided.cpp``), and the loiter is where it returns without one.
6. :attr:`TakeoffStep.SETTLE`: done when in GUIDED, within :attr:`TakeoffTarget.alt_tolerance_m`
   of the altitude and within radius + :attr:`TakeoffTarget.radius_margin_m` of the point.

Every step has a timeout in **sim** seconds (:class:`TakeoffTimeouts`), so a loaded machine
slows the sequence without failing it; a vehicle silent for ``silence_wall_s`` wall seconds, or
whose process ends, fails at once. A failure is a :class:`TakeoffError` naming the vehicle and
the step. The vehicles run in parallel, one thread each (:func:`take_off`); each link sends GCS
heartbeats at 2 Hz of sim time (:mod:`tools.ardupilot.link`), reads continuously, and is closed
at the end, which frees SERIAL2 for MAVProxy or another observer.

:class:`TakeoffSequence` is the sequence without I/O: it reads a
:class:`~tools.ardupilot.link.VehicleState` and returns the commands to send.
"""

from __future__ import annotations

import enum
import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from protocol.arduplane import MODE_GUIDED
from protocol.frames import GeoOrigin, deg_e7
from protocol.mavlink_codec import mavlink
from tools.ardupilot.link import LinkClosedError, SitlLink, VehicleState

__all__ = [
    "ARM_FORCE_CODE",
    "MODE_TAKEOFF",
    "Command",
    "TakeoffAbortedError",
    "TakeoffError",
    "TakeoffResult",
    "TakeoffSequence",
    "TakeoffStep",
    "TakeoffTarget",
    "TakeoffTimeouts",
    "VehicleHandle",
    "take_off",
]

log = logging.getLogger(__name__)

#: ArduPlane's custom mode number of TAKEOFF.
MODE_TAKEOFF: int = mavlink.PLANE_MODE_TAKEOFF
#: ``MAV_CMD_COMPONENT_ARM_DISARM`` param 2 that skips the pre-arm checks (ArduPilot's magic value).
ARM_FORCE_CODE = 21196
#: Metres below ``TKOFF_ALT`` at which the re-positioning is sent (TAKEOFF mode levels off 2 m below).
REPOSITION_BELOW_M = 10.0
#: How often a command is sent when it is rejected or not acknowledged.
COMMAND_ATTEMPTS = 3
#: Messages asked for on the take-off link (id -> Hz of sim time).
STREAM_RATES_HZ = {mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 4.0, mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: 4.0,
                   mavlink.MAVLINK_MSG_ID_HEARTBEAT: 2.0, mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 1.0}


class TakeoffStep(enum.Enum):
    """Where a vehicle is in the sequence (the value says it in words, for error messages)."""

    CONNECT = "connecting to SERIAL2"
    WAIT_GPS = "waiting for the EKF to use GPS"
    SET_TAKEOFF = "switching to TAKEOFF mode"
    ARM = "arming"
    CLIMB = "climbing in TAKEOFF mode"
    REPOSITION = "sending DO_REPOSITION (GUIDED)"
    SETTLE = "settling into the GUIDED loiter"
    DONE = "done"


@dataclass(frozen=True)
class TakeoffTimeouts:
    """Step timeouts: sim seconds for the autopilot's steps, wall seconds for our own.

    Generous multiples of what the steps take (``docs/ardupilot.md``): they only bound a stuck
    vehicle, they do not pace anything.
    """

    connect_wall_s: float = 15.0
    gps_s: float = 120.0
    command_s: float = 10.0
    climb_s: float = 300.0
    settle_s: float = 240.0
    silence_wall_s: float = 20.0

    def for_step(self, step: TakeoffStep) -> float:
        """The sim-time timeout of ``step``."""
        return {TakeoffStep.WAIT_GPS: self.gps_s, TakeoffStep.CLIMB: self.climb_s,
                TakeoffStep.SETTLE: self.settle_s}.get(step, self.command_s * (COMMAND_ATTEMPTS + 1))


@dataclass(frozen=True)
class TakeoffTarget:
    """Where one vehicle is to be handed over.

    Args:
        sysid: the vehicle's system id.
        lat_deg: loiter point latitude, degrees.
        lon_deg: loiter point longitude, degrees.
        alt_m: loiter altitude above home, m.
        radius_m: loiter radius, m.
        takeoff_alt_m: ``TKOFF_ALT``, m.
        alt_tolerance_m: accepted altitude error at hand-over, m.
        radius_margin_m: accepted distance beyond the radius at hand-over, m (ArduPlane loiters
            on a somewhat wider circle than asked).
    """

    sysid: int
    lat_deg: float
    lon_deg: float
    alt_m: float
    radius_m: float
    takeoff_alt_m: float
    alt_tolerance_m: float = 5.0
    radius_margin_m: float = 50.0

    @property
    def reposition_at_m(self) -> float:
        """Relative altitude at which DO_REPOSITION is sent, m."""
        return max(self.takeoff_alt_m - REPOSITION_BELOW_M, 0.5 * self.takeoff_alt_m)

    def distance_m(self, lat_deg: float, lon_deg: float) -> float:
        """Horizontal distance of (lat, lon) from the loiter point, m."""
        e, n, _ = GeoOrigin(self.lat_deg, self.lon_deg, 0.0).geodetic_to_enu(lat_deg, lon_deg, 0.0)
        return math.hypot(float(e), float(n))


@dataclass(frozen=True)
class Command:
    """A command the sequence wants sent: ``COMMAND_LONG``, or ``COMMAND_INT`` when ``frame`` is set."""

    command: int
    params: tuple[float, ...]
    frame: int | None = None
    x: int = 0
    y: int = 0
    z: float = 0.0


class TakeoffError(RuntimeError):
    """One vehicle could not be handed over: which one, at which step, and why."""

    def __init__(self, sysid: int, step: TakeoffStep, detail: str) -> None:
        super().__init__(f"vehicle sysid {sysid}: stuck {step.value}: {detail}")
        self.sysid = sysid
        self.step = step
        self.detail = detail


class TakeoffAbortedError(RuntimeError):
    """The take-off was stopped from outside (a signal, another vehicle's failure)."""


@dataclass
class TakeoffResult:
    """How one vehicle's take-off went.

    Attributes:
        sysid: the vehicle.
        times_s: sim seconds since its boot at which each step was entered (and ``DONE``).
        wall_s: wall seconds from the link's connection to the hand-over.
        alt_m: relative altitude at hand-over, m.
        distance_m: distance from the loiter point at hand-over, m.
    """

    sysid: int
    times_s: dict[str, float] = field(default_factory=dict)
    wall_s: float = 0.0
    alt_m: float = 0.0
    distance_m: float = 0.0


class TakeoffSequence:
    """The steps of the module docstring for one vehicle, without I/O.

    Call :meth:`advance` with the vehicle's latest state and the sim time whenever something
    arrived; send the commands it returns. :attr:`step` is :attr:`TakeoffStep.DONE` at the end.

    Args:
        target: where to hand the vehicle over.
        timeouts: the step timeouts.
    """

    def __init__(self, target: TakeoffTarget, timeouts: TakeoffTimeouts | None = None) -> None:
        self.target = target
        self.timeouts = timeouts or TakeoffTimeouts()
        self.step = TakeoffStep.WAIT_GPS
        self.result = TakeoffResult(target.sysid)
        self._step_since: float | None = None
        self._sent: tuple[Command, float, int] | None = None  # command, sim time sent, attempt

    @property
    def done(self) -> bool:
        """True once handed over."""
        return self.step is TakeoffStep.DONE

    def _enter(self, step: TakeoffStep, now_s: float) -> None:
        self.step = step
        self._step_since = now_s
        self.result.times_s[step.name.lower()] = now_s

    def _fail(self, detail: str) -> TakeoffError:
        return TakeoffError(self.target.sysid, self.step, detail)

    def _send(self, cmd: Command, now_s: float, attempt: int = 1) -> list[Command]:
        self._sent = (cmd, now_s, attempt)
        return [cmd]

    def _acked(self, state: VehicleState, now_s: float) -> tuple[bool, list[Command]]:
        """(accepted, commands to resend) for the command of the current step."""
        assert self._sent is not None
        cmd, sent_at, attempt = self._sent
        result = state.acks.pop(cmd.command, None)
        if result == mavlink.MAV_RESULT_ACCEPTED:
            self._sent = None
            return True, []
        timed_out = result is None and now_s - sent_at > self.timeouts.command_s
        if result is None and not timed_out:
            return False, []
        if attempt >= COMMAND_ATTEMPTS:
            what = "no COMMAND_ACK" if result is None else f"COMMAND_ACK {_result_name(result)}"
            texts = "; ".join(state.texts[-3:]) or "no STATUSTEXT"
            raise self._fail(f"{what} after {attempt} attempts (last texts: {texts})")
        return False, self._send(cmd, now_s, attempt + 1)

    def advance(self, state: VehicleState, now_s: float) -> list[Command]:
        """Move on as far as ``state`` allows at sim time ``now_s``; the commands to send.

        Raises:
            TakeoffError: the current step timed out or a command was refused.
        """
        if self._step_since is None:
            self._enter(self.step, now_s)
        before = self.step
        commands = self._advance(state, now_s)
        assert self._step_since is not None
        if self.step is before and not self.done and now_s - self._step_since > self.timeouts.for_step(self.step):
            raise self._fail(f"timed out after {now_s - self._step_since:.0f} s of sim time ({self._progress(state)})")
        return commands

    def _advance(self, state: VehicleState, now_s: float) -> list[Command]:
        t = self.target
        if self.step is TakeoffStep.WAIT_GPS and state.gps_in_use:
            self._enter(TakeoffStep.SET_TAKEOFF, now_s)
            return self._send(Command(mavlink.MAV_CMD_DO_SET_MODE,
                                      (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MODE_TAKEOFF)), now_s)
        if self.step is TakeoffStep.SET_TAKEOFF:
            ok, resend = self._acked(state, now_s)
            if not ok:
                return resend
            self._enter(TakeoffStep.ARM, now_s)
            return self._send(Command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1, ARM_FORCE_CODE)), now_s)
        if self.step is TakeoffStep.ARM:
            ok, resend = self._acked(state, now_s)
            if not ok:
                return resend
            self._enter(TakeoffStep.CLIMB, now_s)
        if self.step is TakeoffStep.CLIMB and state.rel_alt_m is not None and state.rel_alt_m >= t.reposition_at_m:
            self._enter(TakeoffStep.REPOSITION, now_s)
            return self._send(Command(mavlink.MAV_CMD_DO_REPOSITION,
                                      (-1, mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, t.radius_m, 0),
                                      frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                      x=deg_e7(t.lat_deg), y=deg_e7(t.lon_deg), z=t.alt_m), now_s)
        if self.step is TakeoffStep.REPOSITION:
            ok, resend = self._acked(state, now_s)
            if not ok:
                return resend
            self._enter(TakeoffStep.SETTLE, now_s)
        if self.step is TakeoffStep.SETTLE and self._settled(state):
            assert state.rel_alt_m is not None and state.lat_deg is not None and state.lon_deg is not None
            self.result.alt_m = state.rel_alt_m
            self.result.distance_m = t.distance_m(state.lat_deg, state.lon_deg)
            self._enter(TakeoffStep.DONE, now_s)
        return []

    def _settled(self, state: VehicleState) -> bool:
        t = self.target
        if state.mode != MODE_GUIDED or state.rel_alt_m is None or state.lat_deg is None or state.lon_deg is None:
            return False
        return (abs(state.rel_alt_m - t.alt_m) <= t.alt_tolerance_m
                and t.distance_m(state.lat_deg, state.lon_deg) <= t.radius_m + t.radius_margin_m)

    def _progress(self, state: VehicleState) -> str:
        alt = "?" if state.rel_alt_m is None else f"{state.rel_alt_m:.0f}"
        dist = ("?" if state.lat_deg is None or state.lon_deg is None
                else f"{self.target.distance_m(state.lat_deg, state.lon_deg):.0f}")
        return (f"mode {state.mode}, armed {state.armed}, relative altitude {alt} m, {dist} m from the "
                f"loiter point, GPS in use {state.gps_in_use}")


def _result_name(result: int) -> str:
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return entry.name if entry is not None else str(result)


@dataclass(frozen=True)
class VehicleHandle:
    """What :func:`take_off` needs of one running instance.

    Args:
        target: where to hand it over.
        serial2_port: its SERIAL2 TCP port.
        alive: ``alive() -> bool``, False once its process has ended.
    """

    target: TakeoffTarget
    serial2_port: int
    alive: Callable[[], bool]


def _send_command(link: SitlLink, cmd: Command) -> None:
    if cmd.frame is None:
        link.command_long(cmd.command, *cmd.params)
    else:
        p = cmd.params
        link.command_int(cmd.command, cmd.frame, (p[0], p[1], p[2], p[3]), cmd.x, cmd.y, cmd.z)


def _fly_one(vehicle: VehicleHandle, speedup: float, timeouts: TakeoffTimeouts,
             abort: threading.Event) -> TakeoffResult:
    sysid = vehicle.target.sysid
    try:
        link = SitlLink(vehicle.serial2_port, sysid, speedup=speedup, connect_timeout_s=timeouts.connect_wall_s)
    except OSError as exc:
        raise TakeoffError(sysid, TakeoffStep.CONNECT, f"TCP {vehicle.serial2_port}: {exc}") from exc
    t0 = time.monotonic()
    seq = TakeoffSequence(vehicle.target, timeouts)
    try:
        for msg_id, hz in STREAM_RATES_HZ.items():
            link.set_message_interval(msg_id, hz)
        while not seq.done:
            if abort.is_set():
                raise TakeoffAbortedError(f"vehicle sysid {sysid}: take-off stopped {seq.step.value}")
            try:
                link.pump(0.05)
            except LinkClosedError as exc:
                raise TakeoffError(sysid, seq.step, str(exc)) from exc
            if not vehicle.alive():
                raise TakeoffError(sysid, seq.step, "the autopilot process ended")
            if time.monotonic() - link.last_rx_wall > timeouts.silence_wall_s:
                raise TakeoffError(sysid, seq.step, f"no MAVLink for {timeouts.silence_wall_s:g} s of wall time")
            link.heartbeat_if_due()
            now = link.sim_time_s()
            if now is None:
                continue
            for cmd in seq.advance(link.state, now):
                _send_command(link, cmd)
        seq.result.wall_s = time.monotonic() - t0
        return seq.result
    finally:
        link.close()


def take_off(vehicles: Sequence[VehicleHandle], *, speedup: float, timeouts: TakeoffTimeouts | None = None,
             abort: threading.Event | None = None) -> list[TakeoffResult]:
    """Hand every vehicle over loitering in GUIDED, all in parallel (one thread each).

    Args:
        vehicles: the running instances and their targets.
        speedup: their ``--speedup``.
        timeouts: step timeouts (default :class:`TakeoffTimeouts`).
        abort: set it to stop the take-off (from a signal handler, say); any vehicle's failure
            sets it too, so the others stop at once.

    Returns:
        One :class:`TakeoffResult` per vehicle, in order.

    Raises:
        TakeoffError: the first vehicle that failed (the others' failures are logged).
        TakeoffAbortedError: ``abort`` was set from outside.
    """
    timeouts = timeouts or TakeoffTimeouts()
    abort = abort or threading.Event()
    results: list[TakeoffResult | None] = [None] * len(vehicles)
    errors: list[BaseException] = []

    def run(k: int) -> None:
        try:
            results[k] = _fly_one(vehicles[k], speedup, timeouts, abort)
            r = results[k]
            assert r is not None
            log.info("vehicle sysid %d in GUIDED at %.0f m, %.0f m from its loiter point, %.1f s of sim time "
                     "after boot (%.1f wall s)", r.sysid, r.alt_m, r.distance_m, r.times_s["done"], r.wall_s)
        except BaseException as exc:  # reported by take_off
            errors.append(exc)
            abort.set()

    threads = [threading.Thread(target=run, args=(k,), name=f"takeoff[sysid{v.target.sysid}]", daemon=True)
               for k, v in enumerate(vehicles)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    failures = [e for e in errors if isinstance(e, TakeoffError)]
    for extra in failures[1:]:
        log.error("%s", extra)
    if failures:
        raise failures[0]
    if errors:
        if isinstance(errors[0], TakeoffAbortedError):
            raise TakeoffAbortedError("take-off stopped") from errors[0]
        raise errors[0]
    return [r for r in results if r is not None]
