"""``DynamixelRobot``: the ``Robot`` boundary over dynamixel-sdk (Protocol 1.0) and pyserial.

Per control tick: one GroupSyncWrite of all goal positions, then present
position (and, if asked, speed and load) read servo by servo, since the AX has
neither sync read nor bulk read (the SDK's GroupSyncRead returns
COMM_NOT_AVAILABLE on Protocol 1.0 and GroupBulkRead raises TypeError).
Telemetry (present position, load, voltage, temperature: one 8-byte read) is
read for one servo per tick, round robin, and checked against the
``SafetyPolicy`` there, so no caller can skip it: on every ``read``, and on a
``write`` with no ``read`` since the last one (the runner's move into the start
pose only writes). That read is also the servo's position read for the tick.

The gait keeps its clock whatever the bus does (``hilgait.robot.readplan``):
``torque_on`` measures this bus (``measure``: the median READ round trip and
goal SYNC_WRITE), derives the reply timeout from it, and plans the reads of a
tick; a bus too slow for the safety checks or the goals is refused
(``BusTooSlow``, the fix named). Inside a tick loop ``read`` does the health
read, then positions round robin while the next one still fits before the
tick's write; a joint not read has NaN position and read time in the
``JointState``. A read more than ``PAUSE_S`` after the last one (a trial's
first), or before ``measure``, reads every servo. The blocked-joint watch gets each servo's load, its
position at the same instant and the goal this driver last sent it.

The bus itself (``hilgait.robot.servo_bus``): typed, retried transactions over dynamixel-sdk.

Torque goes off on every exit path: ``__exit__`` (normal end, exception,
Ctrl-C, SIGTERM, which ``__enter__`` turns into ``SystemExit``) blocks the
signals, broadcasts torque-off and reads every servo back, retrying until
``torque_off_timeout_s`` (a bus that comes back is still switched off).
"""

from __future__ import annotations

import logging
import math
import signal
import termios
import threading
from dataclasses import dataclass
from types import TracebackType

import numpy as np
import serial

from hilgait.clock import Clock, WallClock
from hilgait.morphology import AX18_STALL_TORQUE_NM, Morphology
from hilgait.robot import ax18
from hilgait.robot.ax18 import REG
from hilgait.robot.errors import BusError, ServoFault
from hilgait.robot.interface import JointState
from hilgait.robot.jointmap import JointMap, default_joint_map
from hilgait.robot.readplan import ReadPlan, ReadSchedule, plan_reads
from hilgait.robot.safety import SafetyPolicy, StallWatch, Telemetry, check_running, check_start, clamp_targets
from hilgait.robot.servo_bus import HEALTH_BITS, AxPort, Bus, measure_bus

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ServoConfig:
    """What ``configure`` writes (EEPROM only when it differs, to spare it)."""

    return_delay: int = 0  # 2 us units: 0 cuts a 6-servo cycle from 4.2 to 1.2 ms
    compliance_margin: int = 1
    compliance_slope: int = 32
    moving_speed: int = 0  # 0 = the servo's maximum
    torque_limit: int = 1023
    status_return_level: int = 2  # reply to writes too, so configuration is confirmed


READ_MARGIN_S = 1e-3  # of a tick, kept free after the reads and the write (host jitter)
PAUSE_S = 0.25  # a read this long after the last one is not in a tick loop (a late loop never gets here): it reads every servo


class DynamixelRobot:
    """Six (or four) AX-18As on one bus as a ``Robot``; torque is on only inside ``with``."""

    def __init__(
        self,
        port: str | AxPort,
        morph: Morphology,
        joint_map: JointMap | None = None,
        *,
        baud: int = 1_000_000,
        config: ServoConfig = ServoConfig(),
        safety: SafetyPolicy = SafetyPolicy(),
        read_speed_load: bool = False,
        clock: Clock | None = None,
        retries: int = 3,
        latency_ms: float = 16.0,
        margin_ms: float = 2.0,
        torque_off_timeout_s: float = 2.0,
        tick_hz: float = 100.0,
    ) -> None:
        self._morph = morph
        self.joint_map = joint_map or default_joint_map(morph)
        self.joint_map.check_for(morph)
        self.bus = Bus(port, baud, retries, latency_ms, margin_ms)
        self.config, self.safety = config, safety
        self.read_speed_load = read_speed_load
        self._clock = clock or WallClock()
        self.torque_off_timeout_s = torque_off_timeout_s
        self._lower, self._upper = self.joint_map.lower, self.joint_map.upper
        self._ids = self.joint_map.ids
        self._sign = self.joint_map.servo_sign()
        n = len(self._ids)
        self._temp, self._volt, self._load = np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan)
        self._next = 0
        self._pos, self._goal_at, self._sampled = np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan)  # per health read: ticks, rad, s
        self._goal = np.full(n, np.nan)  # rad, the goals last sent
        self._snap: Telemetry | None = None  # the snapshot of the current readings (``_snapshot``); None after a health read
        self._watched = False  # a read ran the watch since the last write
        self._stalled = StallWatch.idle(n)
        self.tick_s = 1.0 / tick_hz
        self.plan = ReadPlan(self.tick_s, n, n, n, 1, 0.0)  # until ``measure``: every servo every tick
        self._schedule = ReadSchedule(self.plan)
        self._read_est, self._budget_s = 0.0, self.tick_s  # s: one READ (running estimate), the tick's read budget
        self._last_read = -math.inf  # s: a read more than PAUSE_S after the last one reads every servo
        self._measured = False
        self._tick_start = -math.inf  # s, the current tick's start on the read loop's grid
        self._signals: dict[int, object] = {}
        self._answered: tuple[int, ...] = ()  # IDs that answered the scan: torque-off confirms these
        self._torque_limit_nm = min(config.torque_limit, 1023) / 1023.0 * AX18_STALL_TORQUE_NM

    @property
    def morphology(self) -> Morphology:
        return self._morph

    @property
    def clock(self) -> Clock:
        return self._clock

    # -- setup ------------------------------------------------------------------
    def verify(self) -> None:
        """Every mapped ID must answer with model 18; the error lists the missing and wrong ones."""
        missing, wrong = [], []
        for i in self._ids:
            model = None
            for _ in range(self.bus.retries + 1):
                model = self.bus.ping(i)
                if model is not None:
                    break
            if model is None:
                missing.append(i)
                continue
            self._answered = tuple(sorted(set(self._answered) | {i}))
            if model != ax18.MODEL_NUMBER:
                wrong.append(f"{i} (model {model})")
        if missing or wrong:
            raise BusError(
                f"{self.bus.name}: expected AX-18A (model 18) at IDs {list(self._ids)}; "
                + (f"no answer from {missing}; " if missing else "") + (f"wrong model at {', '.join(wrong)}; " if wrong else "")
                + f"check power, cabling and baud ({self.bus.baud}), or run `hilgait scan --port {self.bus.name}`"
            )

    def configure(self) -> None:
        """Return delay, CW/CCW limits from the joint map (EEPROM, written only if different), compliance, speed, torque limit."""
        c = self.config
        cw, ccw = self.joint_map.tick_limits
        for k, i in enumerate(self._ids):
            self.bus.write(i, REG["torque_enable"].address, 1, 0)
            settings = (
                ("return_delay_time", c.return_delay), ("cw_angle_limit", int(cw[k])), ("ccw_angle_limit", int(ccw[k])), ("status_return_level",
                c.status_return_level),
            )
            for name, value in settings:
                r = REG[name]
                if self.bus.read(i, r.address, r.size) != value:
                    self.bus.write(i, r.address, r.size, value)
            for name, value in (("cw_compliance_margin", c.compliance_margin), ("ccw_compliance_margin", c.compliance_margin),
                                ("cw_compliance_slope", c.compliance_slope), ("ccw_compliance_slope", c.compliance_slope),
                                ("moving_speed", c.moving_speed), ("torque_limit", c.torque_limit)):
                r = REG[name]
                self.bus.write(i, r.address, r.size, value)

    def use_config(self, config: ServoConfig) -> None:
        """What the next ``torque_on`` writes (the servo bench's torque limits and speed caps); the stall watch follows its torque limit."""
        self.config = config
        self._torque_limit_nm = min(config.torque_limit, 1023) / 1023.0 * AX18_STALL_TORQUE_NM

    def __enter__(self) -> DynamixelRobot:
        self.torque_on()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        confirmed = self._shutdown()
        if not confirmed and exc_type is None:
            raise BusError(f"{self.bus.name}: could not confirm torque off on every servo within {self.torque_off_timeout_s} s: cut the servo power")

    def torque_on(self) -> None:
        """Open the port, verify and configure the servos, check the start window, hold the joints, torque on."""
        self._install_signals()
        try:
            self.bus.open()
            self.verify()
            self.configure()
            check_start(self.telemetry(), self.safety)
            self.measure()
            cw, ccw = self.joint_map.tick_limits
            hold = np.clip(self._read_positions(), cw, ccw)  # hold where it is (a joint may rest a tick past a limit)
            self.bus.sync_write(REG["goal_position"].address, 2, dict(zip(self._ids, (int(t) for t in hold))))
            self._goal = self.joint_map.to_rad(hold)
            self.bus.sync_write(REG["torque_enable"].address, 1, {i: 1 for i in self._ids})
            self._stalled = StallWatch.idle(len(self._ids))
        except BaseException:
            self._shutdown()
            raise

    def measure(self) -> ReadPlan:
        """Time this bus, wait for replies as long as it needs, and plan each tick's reads; ``BusTooSlow`` (the fix named) when it cannot keep the tick."""
        timing = measure_bus(self.bus, list(self._ids), self._clock)
        self.plan = plan_reads(timing, len(self._ids), self.tick_s, READ_MARGIN_S)
        self.bus.expect_replies_within(timing.read_s)
        self._schedule = ReadSchedule(self.plan)
        self._read_est, self._budget_s = timing.read_s, self.tick_s - timing.write_s - READ_MARGIN_S
        self._last_read, self._measured = -math.inf, True
        log.info(
            "%s: a read takes %.2f ms, a goal write %.2f ms; %s", self.bus.name, timing.read_s * 1e3, timing.write_s * 1e3,
            self.plan.describe(self.safety.stall_s),
        )
        return self.plan

    def torque_off(self) -> None:
        """Torque off on every servo and close the port; ``BusError`` if that could not be confirmed."""
        self.__exit__(None, None, None)

    def _shutdown(self) -> bool:
        """Torque off (signals blocked: nothing interrupts it), close the port, restore signal handlers."""
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        try:
            return self._broadcast_torque_off() if self.bus.port.is_open else not self._answered
        finally:
            self.bus.close()
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
            self._restore_signals()

    def _broadcast_torque_off(self) -> bool:
        """Broadcast torque-off and read back every servo that answered the scan, until all confirm or the timeout passes."""
        clock = self._clock
        deadline = clock.now() + self.torque_off_timeout_s
        pending = list(self._answered)
        while True:
            try:
                self.bus.broadcast(REG["torque_enable"].address, 1, 0)
                still = []
                for i in pending:
                    try:
                        if self.bus.read(i, REG["torque_enable"].address, 1) != 0:
                            still.append(i)
                    except ServoFault:
                        pass  # a faulted servo still answered; its torque byte is checked on the next pass
                    except BusError:
                        still.append(i)
                pending = still
            except (BusError, OSError, termios.error, serial.SerialException):
                pass  # a port that vanished (a pty whose rig ended, an unplugged adapter): keep trying until the deadline, then say so
            if not pending:
                return True
            if clock.now() > deadline:
                log.error("torque off not confirmed on servos %s", pending)
                return False
            clock.sleep_until(clock.now() + 0.02)

    def _install_signals(self) -> None:
        if threading.current_thread() is not threading.main_thread() or self._signals:
            return  # off the main thread, or installed already (a torque-on while on): the handlers to restore are kept

        def on_term(signum: int, frame: object) -> None:
            raise SystemExit(128 + signum)

        self._signals = {signal.SIGTERM: signal.signal(signal.SIGTERM, on_term)}
        if signal.getsignal(signal.SIGINT) in (signal.SIG_DFL, signal.SIG_IGN):
            self._signals[signal.SIGINT] = signal.signal(signal.SIGINT, signal.default_int_handler)

    def _restore_signals(self) -> None:
        for sig, handler in self._signals.items():
            signal.signal(sig, handler)  # type: ignore[arg-type]
        self._signals = {}

    # -- per tick ---------------------------------------------------------------
    def write(self, targets: np.ndarray) -> None:
        """Clamp to the joint limits (rad, then CW/CCW ticks) and send one SYNC_WRITE of goal positions."""
        ticks = self.goal_ticks(targets)
        self.bus.sync_write(REG["goal_position"].address, 2, dict(zip(self._ids, (int(t) for t in ticks))))
        self._goal = self.joint_map.to_rad(ticks)
        if not self._watched:  # a tick that only writes (the move into the start pose) is watched too
            self._telemetry_step(self._clock.now())
        self._watched = False

    def goal_ticks(self, targets: np.ndarray) -> np.ndarray:
        """The goal ticks ``write`` sends for ``targets``: always within the joint and tick limits."""
        return self.joint_map.to_ticks(clamp_targets(targets, self._lower, self._upper))

    def _read_positions(self) -> np.ndarray:
        return np.array([self.bus.read(i, REG["present_position"].address, 2) for i in self._ids])

    def read(self) -> JointState:
        """One servo's health (its position too), then positions round robin while each still fits before the tick's write.

        Inside a read loop (measured, and the last read less than ``PAUSE_S`` ago, however late) the plan's reads;
        otherwise (the start pose, the first read after the move into it, calibration) every servo.
        A joint not read has NaN position, velocity, effort and read time.
        """
        clock = self._clock
        t = clock.now()
        n = len(self._ids)
        paced = self._measured and t - self._last_read <= PAUSE_S
        self._last_read = t
        positions, health = self._schedule.next_tick()
        if not paced:
            positions = [k for k in range(n) if k != health]
        got: list[tuple[int, float, bytes]] = [(health, t, self._telemetry_step(t, health))]  # raises on heat, voltage, a blocked joint
        size = 6 if self.read_speed_load else 2
        # The tick's start on the loop's grid: a read that starts late (the caller's own work, a busy host) has less time.
        start = self._tick_start + self.tick_s if paced else t
        start = t if not start - 0.5 * self.tick_s <= t <= start + self.tick_s else start
        self._tick_start = start
        deadline = start + self._budget_s
        for j, k in enumerate(positions):
            start = clock.now()
            if paced and start + self._read_est > deadline:
                self._schedule.unread(positions[j:])  # the bus is slower than measured: they come first next tick
                break
            got.append((k, start, self.bus.read_bytes(self._ids[k], REG["present_position"].address, size)))
            self._read_est += 0.1 * (clock.now() - start - self._read_est)
        self._watched = True
        idx = np.array([k for k, _, _ in got])
        ticks, read_t = np.full(n, np.nan), np.full(n, np.nan)
        velocity, effort = np.full(n, np.nan), np.full(n, np.nan)
        ticks[idx] = [int.from_bytes(r[0:2], "little") for _, _, r in got]
        read_t[idx] = [s for _, s, _ in got]
        if self.read_speed_load:
            velocity[idx] = self._sign[idx] * ax18.speed_raw_to_rad_s(np.array([int.from_bytes(r[2:4], "little") for _, _, r in got]))
            effort[idx] = self._sign[idx] * ax18.load_raw_to_nm(np.array([int.from_bytes(r[4:6], "little") for _, _, r in got]))
        return JointState(t=t, position=self.joint_map.to_rad(ticks), velocity=velocity, effort=effort, read_t=read_t)

    def _read_health(self, k: int, tolerate: int = 0) -> bytes:
        t = self._clock.now()
        raw = self.bus.read_bytes(self._ids[k], REG["present_position"].address, 8, tolerate)  # position, speed, load (2 each), voltage, temperature
        self._snap = None  # the next snapshot copies the new readings
        self._pos[k] = int.from_bytes(raw[0:2], "little")  # ticks; rad in the snapshot
        self._goal_at[k], self._sampled[k] = self._goal[k], t
        self._load[k] = self._sign[k] * float(ax18.load_raw_to_nm(int.from_bytes(raw[4:6], "little")))
        self._volt[k] = ax18.voltage_raw_to_v(raw[6])
        self._temp[k] = ax18.temperature_raw_to_c(raw[7])
        return raw

    def _telemetry_step(self, t: float, k: int | None = None) -> bytes:
        """One servo's health per tick (``k``, or the next in the round robin); the safety policy runs on every refresh. Returns the 8 bytes read."""
        raw = self._read_health(self._schedule.next_health() if k is None else k)
        tel = self._snapshot(t)
        if np.isfinite(tel.temperature_c).all():
            self._stalled = check_running(tel, self.safety, self._stalled, self._torque_limit_nm)
        return raw

    def _snapshot(self, t: float) -> Telemetry:
        """The health readings at ``t``: copies, made once per health read (a tick's safety check and the runner's load log
        share them; a ``Telemetry`` is frozen and nothing changes its arrays)."""
        snap = self._snap
        if snap is None:
            snap = self._snap = Telemetry(
                t, self._ids, self._temp.copy(), self._volt.copy(), self._load.copy(), self._sampled.copy(), self.joint_map.to_rad(self._pos),
                self._goal_at.copy(),
            )
        elif snap.t != t:
            snap = Telemetry(t, snap.ids, snap.temperature_c, snap.voltage_v, snap.load_nm, snap.sampled_t, snap.position_rad, snap.goal_rad)
        return snap

    def telemetry(self) -> Telemetry:
        """Read every servo's temperature (C), voltage (V) and load (N m) now.

        Outside ``with`` (torque off, between trials) the port is opened for the
        reads and closed again, so a resting session can watch its servos cool.
        """
        opened = not self.bus.port.is_open
        if opened:
            self.bus.open()
        try:
            for k in range(len(self._ids)):
                # A hot or under-volted servo sets those bits in every reply until it recovers:
                # here they are the very readings asked for, not a fault.
                self._read_health(k, tolerate=HEALTH_BITS)
        finally:
            if opened:
                self.bus.close()
        return self._snapshot(self._clock.now())

    def latest_telemetry(self) -> Telemetry:
        """The newest round-robin readings (one servo refreshed per tick), without bus traffic."""
        return self._snapshot(self._clock.now())
