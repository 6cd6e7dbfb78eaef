"""A Dynamixel Protocol 2.0 servo-chain emulator on a pseudo-terminal, with fault injection.

The real ``dynamixel_sdk`` opens :attr:`ServoEmulator.port` (the pty's slave
path) as it would open ``/dev/ttyUSB0``; a thread serves the master side.  It
speaks Protocol 2.0: instruction and status packets with the FF FF FD 00
header, byte stuffing and CRC-16 (the ROBOTIS polynomial 0x8005), and the
instructions PING, READ, WRITE, SYNC READ, SYNC WRITE and REBOOT over the part
of the X-series (XM430-W350) control table postgrasp uses, indirect addressing
included.  Error bits: CRC, instruction, data-length, data-limit and access
errors in the status packet's error byte, the alert bit (0x80) while the
Hardware Error Status (address 70) is non-zero.

Faults (set the attributes at any time, they are read per packet):

- ``loss``: probability that an instruction packet, or a status packet, is lost;
- ``corrupt``: probability that a status packet has one byte flipped;
- ``silent``: set of IDs that stop answering (and ignore writes), as an unplugged servo;
- ``delay_s``: extra latency before every status packet;
- a client at another baud rate than the servos' (``baudrate``, their Baud Rate (8)): no answer;
- :meth:`ServoEmulator.inject_hardware_error`: overload (0x20), overheating (0x04), ...: the
  servo sets its Hardware Error Status, drops torque, and flags every status packet.

Every goal position that reaches a servo over the bus (accepted or not) is
recorded in :attr:`ServoEmulator.goal_log` as ``(id, raw_int32)`` for safety properties,
every torque write in :attr:`ServoEmulator.torque_log`, and the count of every instruction received
(with a valid CRC) in :attr:`ServoEmulator.instructions`.  :meth:`ServoEmulator.freeze` holds every
servo where it is (a motion that takes as long as the plant behind it, see :mod:`postgrasp.twin`).

:mod:`postgrasp.twin` closes the loop on it (goal positions drive a plant, whose pose is
streamed over UDP); ``postgrasp twin`` serves both from their own process.  Only the standard
library is used here.

One file (over 400 lines) because it is one thing: the protocol, one servo's control table and the
chain behind the pty.
"""

from __future__ import annotations

import collections
import fcntl
import os
import random
import select
import struct
import termios
import threading
import time
import tty

__all__ = ["ServoEmulator", "Servo", "crc16", "packet", "status_packet", "start_positions"]

# ----------------------------------------------------------------------------- protocol

HEADER = b"\xff\xff\xfd\x00"
INST_PING, INST_READ, INST_WRITE, INST_REBOOT = 0x01, 0x02, 0x03, 0x08
INST_STATUS, INST_SYNC_READ, INST_SYNC_WRITE = 0x55, 0x82, 0x83
BROADCAST = 0xFE
ERR_RESULT, ERR_INSTRUCTION, ERR_CRC, ERR_RANGE, ERR_LENGTH, ERR_LIMIT, ERR_ACCESS = 1, 2, 3, 4, 5, 6, 7
ALERT = 0x80

# X-series (XM430-W350) control table items
ADDR_MODEL, ADDR_ID, ADDR_BAUD_RATE, ADDR_OPERATING_MODE, ADDR_CURRENT_LIMIT = 0, 7, 8, 11, 38
ADDR_MAX_POS, ADDR_MIN_POS, ADDR_TORQUE, ADDR_HW_ERROR = 48, 52, 64, 70
ADDR_GOAL_CURRENT, ADDR_GOAL_POSITION, ADDR_MOVING = 102, 116, 122
ADDR_PRESENT_CURRENT, ADDR_PRESENT_VELOCITY, ADDR_PRESENT_POSITION, ADDR_TEMPERATURE = 126, 128, 132, 146
ADDR_INDIRECT_ADDRESS, ADDR_INDIRECT_DATA, N_INDIRECT = 168, 224, 28
EEPROM_END = 64
TABLE_SIZE = 256
MODEL_XM430_W350 = 1020
#: Baud Rate (8) of the XM430-W350: value -> bits/s.
BAUD_CODES = {0: 9600, 1: 57600, 2: 115200, 3: 1_000_000, 4: 2_000_000, 5: 3_000_000, 6: 4_000_000, 7: 4_500_000}
#: The emulated servos' baud rate by default (that of examples/hand-emulated.toml).
DEFAULT_BAUDRATE = 1_000_000
#: Linux's TCGETS2 ioctl (struct termios2: c_ispeed, c_ospeed at bytes 36..44), the line's speed in bits/s.
_TCGETS2, _TERMIOS2_SIZE = 0x802C542A, 44


def _crc_table() -> list[int]:
    table = []
    for i in range(256):
        crc = i << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return table


_CRC = _crc_table()


def crc16(data: bytes) -> int:
    """CRC-16 of Protocol 2.0 (polynomial 0x8005, initial value 0)."""
    crc = 0
    for b in data:
        crc = ((crc << 8) ^ _CRC[((crc >> 8) ^ b) & 0xFF]) & 0xFFFF
    return crc


def stuff(payload: bytes) -> bytes:
    """Byte stuffing: 0xFD after every FF FF FD in instruction/parameters."""
    out = bytearray()
    for b in payload:
        out.append(b)
        if b == 0xFD and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF:
            out.append(0xFD)
    return bytes(out)


def unstuff(payload: bytes) -> bytes:
    out = bytearray()
    i = 0
    while i < len(payload):
        b = payload[i]
        out.append(b)
        header = len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF
        if b == 0xFD and header and i + 1 < len(payload) and payload[i + 1] == 0xFD:
            i += 1  # drop the stuffed byte
        i += 1
    return bytes(out)


def packet(dxl_id: int, instruction: int, params: bytes) -> bytes:
    """A complete Protocol 2.0 packet (header, id, length, instruction, stuffed params, CRC)."""
    body = stuff(bytes([instruction]) + params)
    head = HEADER + bytes([dxl_id]) + struct.pack("<H", len(body) + 2)
    raw = head + body
    return raw + struct.pack("<H", crc16(raw))


def status_packet(dxl_id: int, error: int, params: bytes = b"") -> bytes:
    return packet(dxl_id, INST_STATUS, bytes([error]) + params)


# ----------------------------------------------------------------------------- one servo


class Servo:
    """One X-series servo: a control table and a first-order motion model."""

    def __init__(self, dxl_id: int, position: int = 2048, speed_ticks_s: float = 20000.0, load_ma: float = 40.0,
                 baudrate: int = DEFAULT_BAUDRATE):
        codes = {rate: code for code, rate in BAUD_CODES.items()}
        if baudrate not in codes:
            raise ValueError(f"baudrate = {baudrate}: not a Baud Rate (8) of the servo (one of {sorted(codes)})")
        self.id = dxl_id
        self.table = bytearray(TABLE_SIZE)
        self._put(ADDR_MODEL, 2, MODEL_XM430_W350)
        self._put(ADDR_ID, 1, dxl_id)
        self._put(ADDR_BAUD_RATE, 1, codes[baudrate])
        self._put(ADDR_OPERATING_MODE, 1, 3)
        self._put(ADDR_CURRENT_LIMIT, 2, 1193)
        self._put(ADDR_MAX_POS, 4, 4095)
        self._put(ADDR_MIN_POS, 4, 0)
        self._put(ADDR_GOAL_POSITION, 4, position)
        self._put(ADDR_TEMPERATURE, 1, 32)
        self.position = float(position)
        self.speed = speed_ticks_s
        self.load = load_ma
        self.frozen = False  # held in place (the motion behind it is still running)
        self.t = time.monotonic()
        self._sync_present()

    # raw table access
    def _put(self, addr: int, n: int, value: int) -> None:
        self.table[addr : addr + n] = int(value & ((1 << (8 * n)) - 1)).to_bytes(n, "little")

    def get(self, addr: int, n: int, signed: bool = False) -> int:
        return int.from_bytes(self.table[addr : addr + n], "little", signed=signed)

    @property
    def baudrate(self) -> int | None:
        """The rate it listens at (bits/s), from its Baud Rate (8) register (None: an unknown value)."""
        return BAUD_CODES.get(self.table[ADDR_BAUD_RATE])

    @property
    def torque(self) -> bool:
        return bool(self.table[ADDR_TORQUE])

    @property
    def hardware_error(self) -> int:
        return self.table[ADDR_HW_ERROR]

    def _resolve(self, addr: int) -> int:
        """Indirect data i reads and writes the item at indirect address i."""
        if ADDR_INDIRECT_DATA <= addr < ADDR_INDIRECT_DATA + N_INDIRECT:
            i = addr - ADDR_INDIRECT_DATA
            return self.get(ADDR_INDIRECT_ADDRESS + 2 * i, 2)
        return addr

    def update(self) -> None:
        """Advance the motion model to now."""
        now = time.monotonic()
        dt, self.t = now - self.t, now
        if self.torque and not self.frozen:
            goal = self.get(ADDR_GOAL_POSITION, 4, signed=True)
            step = self.speed * dt
            err = goal - self.position
            self.position = goal if abs(err) <= step else self.position + step * (1 if err > 0 else -1)
        self._sync_present()

    def _sync_present(self) -> None:
        goal = self.get(ADDR_GOAL_POSITION, 4, signed=True)
        pos = int(round(self.position))
        moving = self.torque and pos != goal
        self._put(ADDR_PRESENT_POSITION, 4, pos)
        self._put(ADDR_MOVING, 1, int(moving))
        cur = (self.load + (120.0 if moving else 0.0)) / 2.69 if self.torque else 0.0
        self._put(ADDR_PRESENT_CURRENT, 2, int(cur))

    def read(self, addr: int, n: int) -> tuple[int, bytes]:
        if addr < 0 or addr + n > TABLE_SIZE or n <= 0:
            return ERR_ACCESS, b""
        self.update()
        out = bytes(self.table[self._resolve(a)] for a in range(addr, addr + n))
        return 0, out

    def write(self, addr: int, data: bytes, log: list | None = None, torque_log: list | None = None) -> int:
        """Write ``data`` at ``addr``; returns the status error number (0 = ok)."""
        if addr < 0 or addr + len(data) > TABLE_SIZE:
            return ERR_ACCESS
        self.update()
        targets = [self._resolve(a) for a in range(addr, addr + len(data))]
        if self.torque and any(t < EEPROM_END for t in targets):
            return ERR_ACCESS  # EEPROM is writable with torque off only
        staged = bytearray(self.table)
        for t, b in zip(targets, data):
            staged[t] = b
        goal_touched = any(ADDR_GOAL_POSITION <= t < ADDR_GOAL_POSITION + 4 for t in targets)
        goal = int.from_bytes(staged[ADDR_GOAL_POSITION : ADDR_GOAL_POSITION + 4], "little", signed=True)
        if goal_touched and log is not None:
            log.append((self.id, goal))
        if any(t == ADDR_TORQUE for t in targets):
            if torque_log is not None:
                torque_log.append((self.id, staged[ADDR_TORQUE]))
            if staged[ADDR_TORQUE] and self.hardware_error:
                return ERR_RESULT  # a servo in shutdown refuses torque until rebooted
        if goal_touched:
            lo = int.from_bytes(staged[ADDR_MIN_POS : ADDR_MIN_POS + 4], "little", signed=True)
            hi = int.from_bytes(staged[ADDR_MAX_POS : ADDR_MAX_POS + 4], "little", signed=True)
            if not lo <= goal <= hi:
                return ERR_LIMIT  # out-of-limit goals are ignored
        self.table[:] = staged
        self._sync_present()
        return 0


# ----------------------------------------------------------------------------- the chain


class ServoEmulator:
    """A chain of servos behind one pseudo-terminal.

    Parameters
    ----------
    ids : sequence of int
        Servo IDs on the bus.
    positions : dict of int to int, optional
        Initial present (and goal) position of each servo, in ticks.
    speed_ticks_s : float
        Motion speed of the emulated servos.
    seed : int
        Seed of the fault-injection random stream.
    baudrate : int
        The servos' baud rate (their Baud Rate (8) register).  A servo answers only what
        was sent at its rate: a client that opened the pty at another one (the rate it
        set is read on the emulator's side, :meth:`line_baudrate`) gets no answer, as a
        real servo would see garbage.
    """

    def __init__(self, ids, positions=None, speed_ticks_s: float = 20000.0, seed: int = 0,
                 baudrate: int = DEFAULT_BAUDRATE):
        positions = positions or {}
        self.servos = {i: Servo(i, positions.get(i, 2048), speed_ticks_s, baudrate=baudrate) for i in ids}
        self._deaf: set[int] = set()  # servos not at the line's rate (for the packets being handled)
        self.loss = 0.0
        self.corrupt = 0.0
        self.silent: set[int] = set()
        self.delay_s = 0.0
        self.rng = random.Random(seed)
        self.goal_log: list[tuple[int, int]] = []
        self.torque_log: list[tuple[int, int]] = []
        self.counts = {"rx": 0, "tx": 0, "lost": 0, "corrupted": 0, "crc_errors": 0, "wrong_baud": 0}
        self.instructions: collections.Counter = collections.Counter()  # instruction code -> packets received
        self.on_goal = None  # callable(dict id -> goal ticks) after a write that changed goals
        self.lock = threading.RLock()
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.port = os.ttyname(self.slave)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="servo-emulator", daemon=True)
        self._buf = bytearray()

    # lifecycle
    def start(self) -> "ServoEmulator":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self) -> "ServoEmulator":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # faults
    def inject_hardware_error(self, dxl_id: int, bits: int) -> None:
        """Set Hardware Error Status bits (0x20 overload, 0x04 overheating, ...) and drop torque."""
        with self.lock:
            s = self.servos[dxl_id]
            s.update()
            s.table[ADDR_HW_ERROR] |= bits
            s.table[ADDR_TORQUE] = 0
            s._sync_present()

    def place(self, positions: dict[int, int]) -> None:
        """Put servos at positions (ticks, present and goal), as if moved there by hand."""
        with self.lock:
            for sid, t in positions.items():
                s = self.servos[sid]
                s._put(ADDR_GOAL_POSITION, 4, t)
                s.position = float(t)
                s._sync_present()

    def freeze(self, frozen: bool = True) -> None:
        """Hold every servo at its present position (``True``) or let it move on to its goal.

        A twin freezes the chain while its plant carries out a motion, so the servos report
        "moving" (and do not settle) until the plant's pose has caught up.
        """
        with self.lock:
            for s in self.servos.values():
                s.update()
                s.frozen = bool(frozen)

    def goals(self) -> dict[int, int]:
        with self.lock:
            return {i: s.get(ADDR_GOAL_POSITION, 4, signed=True) for i, s in self.servos.items()}

    def torques(self) -> dict[int, bool]:
        with self.lock:
            return {i: s.torque for i, s in self.servos.items()}

    def line_baudrate(self) -> int | None:
        """The baud rate the client set on the pty (bits/s), or None where it cannot be read.

        The SDK (pyserial) sets it with termios on its side; a pty keeps one set of
        attributes, read here with Linux's TCGETS2 (any rate, custom ones too), else
        with :func:`termios.tcgetattr` for the standard rates.
        """
        try:
            buf = bytearray(_TERMIOS2_SIZE)
            fcntl.ioctl(self.slave, _TCGETS2, buf)
            return struct.unpack_from("<I", buf, 40)[0]  # c_ospeed
        except (OSError, ValueError):
            pass
        try:
            code = termios.tcgetattr(self.slave)[5]
        except (OSError, termios.error):
            return None
        names = {getattr(termios, f"B{r}", None): r for r in BAUD_CODES.values()}
        return names.get(code)

    def _listen(self) -> None:
        """Which servos hear the bytes just received: those at the line's rate."""
        rate = self.line_baudrate()
        self._deaf = set() if rate is None else {i for i, s in self.servos.items() if s.baudrate != rate}
        if self._deaf:
            self.counts["wrong_baud"] += 1

    # serving
    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self.master], [], [], 0.05)
            except (OSError, ValueError):
                return
            if not ready:
                continue
            try:
                chunk = os.read(self.master, 4096)
            except OSError:
                return
            self._buf.extend(chunk)
            with self.lock:
                self._listen()
            for pkt in self._packets():
                self._handle(pkt)

    def _packets(self):
        buf = self._buf
        while True:
            start = buf.find(HEADER)
            if start < 0:
                del buf[: max(0, len(buf) - 3)]
                return
            del buf[:start]
            if len(buf) < 7:
                return
            length = buf[5] | (buf[6] << 8)
            total = 7 + length
            if length < 3 or length > 1024:
                del buf[:1]
                continue
            if len(buf) < total:
                return
            raw = bytes(buf[:total])
            del buf[:total]
            yield raw

    def _send(self, data: bytes) -> None:
        with self.lock:
            lost = self.loss and self.rng.random() < self.loss
            corrupt = self.corrupt and self.rng.random() < self.corrupt
        if lost:
            self.counts["lost"] += 1
            return
        if corrupt:
            self.counts["corrupted"] += 1
            b = bytearray(data)
            b[self.rng.randrange(7, len(b))] ^= 0x5A
            data = bytes(b)
        if self.delay_s:
            time.sleep(self.delay_s)
        self.counts["tx"] += 1
        try:
            os.write(self.master, data)
        except OSError:
            pass

    def _handle(self, raw: bytes) -> None:
        self.counts["rx"] += 1
        with self.lock:
            if self.loss and self.rng.random() < self.loss:
                self.counts["lost"] += 1
                return
        dxl_id = raw[4]
        if crc16(raw[:-2]) != (raw[-2] | (raw[-1] << 8)):
            self.counts["crc_errors"] += 1
            if dxl_id in self.servos and not self._mute(dxl_id):
                self._send(status_packet(dxl_id, ERR_CRC | self._alert(dxl_id)))
            return
        body = unstuff(raw[7:-2])
        inst, params = body[0], body[1:]
        self.instructions[inst] += 1
        replies: list[bytes] = []
        changed: dict[int, int] = {}
        with self.lock:
            if inst == INST_SYNC_WRITE and dxl_id == BROADCAST:
                if len(params) < 4:
                    return
                addr, n = struct.unpack("<HH", params[:4])
                data = params[4:]
                for off in range(0, len(data) - n + 1, n + 1):
                    sid, chunk = data[off], data[off + 1 : off + 1 + n]
                    s = self.servos.get(sid)
                    if s is None or self._mute(sid):
                        continue
                    before = s.get(ADDR_GOAL_POSITION, 4, signed=True)
                    s.write(addr, chunk, self.goal_log, self.torque_log)
                    after = s.get(ADDR_GOAL_POSITION, 4, signed=True)
                    if after != before:
                        changed[sid] = after
            elif inst == INST_SYNC_READ and dxl_id == BROADCAST:
                if len(params) < 4:
                    return
                addr, n = struct.unpack("<HH", params[:4])
                for sid in params[4:]:
                    s = self.servos.get(sid)
                    if s is None or self._mute(sid):
                        continue
                    err, data = s.read(addr, n)
                    replies.append(status_packet(sid, err | self._alert(sid), data))
            else:
                s = self.servos.get(dxl_id)
                if s is None or self._mute(dxl_id):
                    return
                if inst == INST_PING:
                    replies.append(status_packet(dxl_id, self._alert(dxl_id), struct.pack("<HB", MODEL_XM430_W350, 52)))
                elif inst == INST_READ:
                    if len(params) != 4:
                        replies.append(status_packet(dxl_id, ERR_LENGTH))
                    else:
                        addr, n = struct.unpack("<HH", params)
                        err, data = s.read(addr, n)
                        replies.append(status_packet(dxl_id, err | self._alert(dxl_id), data))
                elif inst == INST_WRITE:
                    if len(params) < 3:
                        replies.append(status_packet(dxl_id, ERR_LENGTH))
                    else:
                        addr = params[0] | (params[1] << 8)
                        before = s.get(ADDR_GOAL_POSITION, 4, signed=True)
                        err = s.write(addr, params[2:], self.goal_log, self.torque_log)
                        after = s.get(ADDR_GOAL_POSITION, 4, signed=True)
                        if after != before:
                            changed[dxl_id] = after
                        replies.append(status_packet(dxl_id, err | self._alert(dxl_id)))
                elif inst == INST_REBOOT:
                    s.table[ADDR_HW_ERROR] = 0
                    s.table[ADDR_TORQUE] = 0
                    replies.append(status_packet(dxl_id, 0))
                else:
                    replies.append(status_packet(dxl_id, ERR_INSTRUCTION))
        if changed and self.on_goal is not None:
            self.on_goal(changed)
        for r in replies:
            self._send(r)

    def _mute(self, dxl_id: int) -> bool:
        """An unplugged servo (``silent``) or one at another baud rate than the line's: it neither hears nor answers."""
        return dxl_id in self.silent or dxl_id in self._deaf

    def _alert(self, dxl_id: int) -> int:
        return ALERT if self.servos[dxl_id].hardware_error else 0


def start_positions(hand) -> dict[int, int]:
    """Emulator start positions (ticks) matching the planner's initial references of a hand config."""
    ticks = hand.refs_to_ticks(hand.planner.motors.initial)
    return {s.id: t for s, t in zip(hand.servos, ticks)}
