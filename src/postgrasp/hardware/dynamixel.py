"""Dynamixel X-series servos over Protocol 2.0, on the official ``dynamixel-sdk``.

Pip extra ``dynamixel``; ``dynamixel_sdk`` is imported here only.

Per step the runtime does one :class:`dynamixel_sdk.GroupSyncWrite` of Goal Position (116) and
one :class:`dynamixel_sdk.GroupSyncRead` of an 11-byte indirect-data block (224..234) that
maps Hardware Error Status (70), Goal Position (116), Present Current (126) and
Present Position (132) of every servo, so one transaction returns all a step
needs.  At :meth:`DynamixelBackend.open` the servos are pinged, and the
operating mode (current-based position, 5), the Current Limit (38), the Min/Max
Position Limits (52/48, the hand's tick range: the servo itself refuses goals
outside it) and the indirect addresses are written when they differ; writing
them needs torque off, and a servo already holding torque with other settings
is refused rather than released.  Goal Current (102) caps the grip current.

A failed transaction is repeated ``retries`` times; then the port is closed and
re-opened up to ``reconnect_attempts`` times; then
:class:`~postgrasp.hardware.MotorCommError` is raised.

The port is locked (:class:`~postgrasp.locks.PortLock`, an advisory ``flock`` on the device) by
:meth:`DynamixelBackend.claim`, before the port is first opened, and held until
:meth:`DynamixelBackend.close` (through reconnections): a second process on the same bus gets
:class:`~postgrasp.locks.PortInUseError` (``<port> is in use by PID <pid>``) without a byte sent.
"""

from __future__ import annotations

import time

import numpy as np

from ..locks import PortLock
from . import HardwareError, MotorCommError
from .config import OPERATING_MODES, MotorsSpec
from .motors import MotorStatus

__all__ = ["DynamixelBackend", "ADDR", "INDIRECT_ITEMS"]

#: X-series control table addresses used.
ADDR = {
    "model": 0,
    "operating_mode": 11,
    "current_limit": 38,
    "max_position_limit": 48,
    "min_position_limit": 52,
    "torque_enable": 64,
    "hardware_error_status": 70,
    "goal_current": 102,
    "goal_position": 116,
    "present_current": 126,
    "present_position": 132,
    "indirect_address_1": 168,
    "indirect_data_1": 224,
}
#: What the status block maps, in order: (name, address, size).
INDIRECT_ITEMS = (("hardware_error_status", 70, 1), ("goal_position", 116, 4), ("present_current", 126, 2),
                  ("present_position", 132, 4))
BLOCK = sum(n for _, _, n in INDIRECT_ITEMS)


def _signed(value: int, bits: int) -> int:
    return value - (1 << bits) if value >= 1 << (bits - 1) else value


class DynamixelBackend:
    """The :class:`~postgrasp.hardware.motors.MotorBackend` for a chain of X-series servos.

    Parameters
    ----------
    spec : MotorsSpec
        Port, baud rate, retries, current limit and the servos with their transmission.
    """

    def __init__(self, spec: MotorsSpec):
        try:
            import dynamixel_sdk as sdk
            import dynamixel_sdk.port_handler as port_module
        except ModuleNotFoundError as exc:
            from ..errors import ConfigError

            raise ConfigError("motors.backend", "dynamixel",
                              f"needs the dynamixel extra: pip install 'postgrasp[dynamixel]' ({exc.name})") from None
        self.sdk = sdk
        # The SDK's reply timeout is 2 * LATENCY_TIMER + 2 ms (+ transfer time): match the adapter.
        port_module.LATENCY_TIMER = spec.latency_timer_ms
        self.spec = spec
        self.servos = spec.servos
        self.names = tuple(s.name for s in spec.servos)
        self.ids = [s.id for s in spec.servos]
        self.port = None
        self.ph = sdk.PacketHandler(2.0)
        self.writer = None
        self.reader = None
        self.retries_total = 0
        self.reconnects = 0
        self.lock = PortLock(spec.port)

    # ------------------------------------------------------------------ port

    def claim(self) -> None:
        """Lock the port for this process (once; before any byte goes on the bus).

        Raises
        ------
        PortInUseError
            Another process holds the port.
        """
        self.lock.acquire()

    def _open_port(self) -> None:
        self.claim()
        sdk = self.sdk
        port = sdk.PortHandler(self.spec.port)
        try:
            ok = port.openPort() and port.setBaudRate(self.spec.baudrate)
        except Exception as exc:  # pyserial raises SerialException (an OSError) or ValueError
            raise MotorCommError(f"cannot open {self.spec.port}: {exc}") from None
        if not ok:
            raise MotorCommError(f"cannot open {self.spec.port} at {self.spec.baudrate} baud")
        self.port = port
        self.writer = sdk.GroupSyncWrite(port, self.ph, ADDR["goal_position"], 4)
        self.reader = sdk.GroupSyncRead(port, self.ph, ADDR["indirect_data_1"], BLOCK)
        for i in self.ids:
            self.reader.addParam(i)

    def _reconnect(self, deadline: float | None = None) -> bool:
        try:
            if self.port is not None:
                self.port.closePort()
        except Exception:
            pass
        self.port = None
        delay = self.spec.reconnect_delay_ms / 1000.0
        if deadline is not None and time.monotonic() + delay > deadline:
            time.sleep(max(0.0, deadline - time.monotonic()))
            return False  # no time left to reconnect before the caller's deadline
        time.sleep(delay)
        try:
            self._open_port()
        except MotorCommError:
            return False
        self.reconnects += 1
        return True

    def _transact(self, what: str, fn, deadline: float | None = None):
        """Run ``fn()`` -> (ok, value, detail) with retries, then reconnections.

        No new attempt starts after ``deadline`` (``time.monotonic()``), so a
        caller with a watchdog is never kept waiting much longer than it allows.
        """
        detail = ""
        attempts = 0
        for reconnect in range(self.spec.reconnect_attempts + 1):
            if deadline is not None and attempts and time.monotonic() > deadline:
                break
            if reconnect and not self._reconnect(deadline):
                detail = f"cannot reopen {self.spec.port}"
                continue
            for _ in range(self.spec.retries + 1):
                if self.port is None:
                    break
                if deadline is not None and attempts and time.monotonic() > deadline:
                    break
                self.port.is_using = False
                try:
                    ok, value, detail = fn()
                except Exception as exc:  # noqa: BLE001 - the port vanished, or the SDK choked on a stray packet
                    ok, value, detail = False, None, f"{exc.__class__.__name__}: {exc}"
                if ok:
                    self.retries_total += attempts
                    return value, attempts
                attempts += 1
                self._drain()
        raise MotorCommError(f"{what} failed after {attempts} attempts ({self.spec.retries} retries, "
                             f"{self.spec.reconnect_attempts} reconnections): {detail}")

    def _drain(self) -> None:
        """After a failed transaction: let a late reply arrive, then drop it (it would answer the next request)."""
        time.sleep(0.002)
        try:
            if self.port is not None:
                self.port.clearPort()
        except Exception:  # noqa: BLE001
            pass

    def _comm(self, result: int, error: int = 0) -> str:
        text = self.ph.getTxRxResult(result) if result != self.sdk.COMM_SUCCESS else ""
        if error:
            text += " " + self.ph.getRxPacketError(error)
        return text.strip()

    def _write(self, sid: int, addr: int, size: int, value: int, what: str) -> None:
        fn = {1: self.ph.write1ByteTxRx, 2: self.ph.write2ByteTxRx, 4: self.ph.write4ByteTxRx}[size]

        def once():
            result, error = fn(self.port, sid, addr, int(value) & ((1 << (8 * size)) - 1))
            # Only the alert bit (a latched hardware error, reported by read()) is tolerated.
            return result == self.sdk.COMM_SUCCESS and (error & 0x7F) == 0, None, self._comm(result, error)

        self._transact(f"writing {what} = {value} to servo id {sid}", once)

    def _read(self, sid: int, addr: int, size: int, what: str) -> int:
        fn = {1: self.ph.read1ByteTxRx, 2: self.ph.read2ByteTxRx, 4: self.ph.read4ByteTxRx}[size]

        def once():
            value, result, error = fn(self.port, sid, addr)
            return result == self.sdk.COMM_SUCCESS and (error & 0x7F) == 0, value, self._comm(result, error)

        return self._transact(f"reading {what} of servo id {sid}", once)[0]

    # ------------------------------------------------------------------ protocol

    def open(self, configure: bool = True) -> MotorStatus:
        """Ping every servo and configure it (see the module docstring); torque is not changed.

        ``configure=False`` (a dry run) writes only the indirect addresses the status
        read needs, never the operating mode, limits or goal current.
        """
        self._open_port()
        mode = OPERATING_MODES[self.spec.operating_mode]
        limit = int(round(self.spec.current_limit_ma / self.spec.current_unit_ma))
        for s in self.servos:

            def ping(sid=s.id):
                model, result, error = self.ph.ping(self.port, sid)
                return result == self.sdk.COMM_SUCCESS, model, self._comm(result, error)

            self._transact(f"pinging servo {s.name!r} (id {s.id})", ping)
            wanted = []
            if configure:
                wanted += [("operating_mode", ADDR["operating_mode"], 1, mode),
                           ("max_position_limit", ADDR["max_position_limit"], 4, s.max_ticks),
                           ("min_position_limit", ADDR["min_position_limit"], 4, s.min_ticks)]
                if mode == 5:
                    wanted.append(("current_limit", ADDR["current_limit"], 2, limit))
            addr = ADDR["indirect_address_1"]
            for name, item, size in INDIRECT_ITEMS:
                for b in range(size):
                    wanted.append((f"indirect address for {name}", addr, 2, item + b))
                    addr += 2
            torque = self._read(s.id, ADDR["torque_enable"], 1, "torque enable")
            for what, a, size, value in wanted:
                if self._read(s.id, a, size, what) == value:
                    continue
                if torque:
                    raise MotorCommError(f"servo {s.name!r} (id {s.id}) holds torque with {what} != {value}; "
                                         f"disable its torque to let postgrasp configure it")
                self._write(s.id, a, size, value, what)
            if configure and mode == 5:
                self._write(s.id, ADDR["goal_current"], 2, limit, "goal current")
        return self.read()

    def read(self, deadline: float | None = None) -> MotorStatus:
        """One GroupSyncRead of the status block of every servo (retried until ``deadline`` at most)."""
        def once():
            reader = self.reader  # a reconnection replaces it
            result = reader.txRxPacket()
            if result != self.sdk.COMM_SUCCESS:
                return False, None, self._comm(result)
            for sid in self.ids:
                if not reader.isAvailable(sid, ADDR["indirect_data_1"], BLOCK):
                    return False, None, f"no data from servo id {sid}"
            return True, {sid: bytes(reader.data_dict[sid]) for sid in self.ids}, ""

        blocks, attempts = self._transact("reading the servo status (sync read)", once, deadline)
        pos, goals, cur, errs, gt = [], [], [], [], []
        for s in self.servos:
            b = blocks[s.id]
            err = b[0]
            goal = _signed(int.from_bytes(b[1:5], "little"), 32)
            current = _signed(int.from_bytes(b[5:7], "little"), 16)
            present = _signed(int.from_bytes(b[7:11], "little"), 32)
            errs.append(err)
            gt.append(goal)
            goals.append(s.ticks_to_deg(goal))
            pos.append(s.ticks_to_deg(present))
            cur.append(current * self.spec.current_unit_ma)
        return MotorStatus(np.array(pos), np.array(goals), np.array(cur), tuple(errs), time.monotonic(),
                           attempts, tuple(gt))

    def command(self, refs) -> list[int]:
        """One GroupSyncWrite of goal positions; each goal clamped to its servo's tick range."""
        refs = np.asarray(refs, dtype=float).reshape(-1)
        if refs.shape != (len(self.servos),) or not np.all(np.isfinite(refs)):
            raise HardwareError(f"refusing to command goals {refs.tolist()}: need {len(self.servos)} finite references")
        ticks = [s.deg_to_ticks(r) for s, r in zip(self.servos, refs)]

        def once():
            w = self.writer  # a reconnection replaces it
            for sid, t in zip(self.ids, ticks):
                data = list(int(t & 0xFFFFFFFF).to_bytes(4, "little"))
                if not w.changeParam(sid, data):
                    w.addParam(sid, data)
            result = w.txPacket()
            return result == self.sdk.COMM_SUCCESS, None, self._comm(result)

        self._transact("writing goal positions (sync write)", once)
        return ticks

    def enable(self, refs) -> None:
        """Goals to ``refs`` first (no jump), then torque on, servo by servo."""
        self.command(refs)
        for s in self.servos:
            self._write(s.id, ADDR["torque_enable"], 1, 1, f"torque enable of {s.name!r}")

    def close(self, torque: bool | None) -> tuple[str, ...]:
        """Torque off if ``torque`` is False (on: left on; None: untouched); close the port, release its lock.

        Best effort: a dead bus is not an error here.  Returns the servos whose torque-off write no
        servo acknowledged (their torque is unknown: they may still hold); empty when every write
        went through or none was asked for.
        """
        if torque is False and self.port is None:
            try:  # a reconnection cut short by a watchdog may have left the port closed
                self._open_port()
            except MotorCommError:
                pass
        failed: list[str] = []
        try:
            if torque is False:
                failed = [s.name for s in self.servos if self.port is None or not self._torque_off(s.id)]
        finally:
            if self.port is not None:
                try:
                    self.port.closePort()
                except Exception:
                    pass
                self.port = None
            self.lock.release()
        return tuple(failed)

    def _torque_off(self, sid: int) -> bool:
        """One torque-off write, tried twice at most (a dead servo must not delay the others); True if acknowledged."""
        for _ in range(2):
            self.port.is_using = False
            try:
                result, err = self.ph.write1ByteTxRx(self.port, sid, ADDR["torque_enable"], 0)
            except (OSError, ValueError, TypeError):
                return False
            if result == self.sdk.COMM_SUCCESS and (err & 0x7F) == 0:
                return True
        return False
