"""Advisory locks on files and devices: one process at a time on a serial bus, one writer per log.

A lock is ``flock(LOCK_EX | LOCK_NB)`` on the file itself (a serial device such as ``/dev/ttyUSB0``,
a pseudo-terminal, an MCAP log): the kernel releases it when the process ends, however it ends, so
no stale lock is ever left behind, and it is the same lock ``pyserial``'s ``exclusive=True`` takes.
Who holds a lock is read from ``/proc/locks`` (Linux; elsewhere the holder is "another process").
"""

from __future__ import annotations

import fcntl
import os
import threading

from .errors import PostgraspError

__all__ = ["PortInUseError", "PortLock", "holder", "try_lock"]


class PortInUseError(PostgraspError):
    """A serial port is held by another process (``<port> is in use by PID <pid> (<its command>)``)."""

    def __init__(self, port: str, pid: int | None):
        self.port = port
        self.pid = pid
        who = "another process" if pid is None else f"PID {pid}{_command(pid)}"
        super().__init__(f"{port} is in use by {who}: stop it first (one process at a time on a servo bus)")


def try_lock(fd: int) -> bool:
    """Take the exclusive advisory lock on ``fd`` without waiting; False when another open file holds it."""
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    return True


def holder(path) -> int | None:
    """The PID holding a ``flock`` on ``path`` (from ``/proc/locks``), or None when unknown."""
    try:
        st = os.stat(path)
        with open("/proc/locks") as fh:
            lines = fh.read().splitlines()
    except OSError:
        return None
    want = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
    for line in lines:
        parts = line.split()
        if len(parts) >= 6 and "->" not in parts and parts[1] == "FLOCK" and parts[5] == want:
            try:
                return int(parts[4])
            except ValueError:
                return None
    return None


def _command(pid: int) -> str:
    """`` (postgrasp run --config hand.toml)``: the holder's command line, shortened, or nothing."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as fh:
            args = [a.decode(errors="replace") for a in fh.read().split(b"\0") if a]
    except OSError:
        return ""
    if len(args) > 2 and args[1:3] == ["-m", "postgrasp"]:
        args = ["postgrasp", *args[3:]]
    text = " ".join(" ".join(a.split()) for a in args)  # one line, whatever the arguments hold
    return f" ({text[:77] + '...' if len(text) > 80 else text})" if text else ""


#: The port locks this process holds: (st_dev, st_ino) of the device -> [descriptor, holders].
_HELD: dict[tuple[int, int], list[int]] = {}
_HELD_LOCK = threading.Lock()


class PortLock:
    """The advisory lock on a serial port, held from :meth:`acquire` to :meth:`release`.

    The device is opened read-only, non-blocking and without becoming the controlling terminal, only
    to hold the lock: nothing is read or written through this descriptor, so taking the lock puts no
    byte on the bus.  A port that does not exist is not locked (opening it fails later, with its own
    message).  The lock keeps other processes out; within this process, locks of the same device
    share one (a backend that was never closed does not lock its own process out).

    Parameters
    ----------
    port : str
        The device path.
    """

    def __init__(self, port: str):
        self.port = port
        self._key: tuple[int, int] | None = None

    @property
    def held(self) -> bool:
        return self._key is not None

    def acquire(self) -> None:
        """Take the lock (again: nothing); :class:`PortInUseError` when another process holds it."""
        if self._key is not None:
            return
        try:
            fd = os.open(self.port, os.O_RDONLY | os.O_NOCTTY | os.O_NONBLOCK | os.O_CLOEXEC)
        except OSError:
            return  # no such device (or no access): the port's own open reports it
        st = os.fstat(fd)
        key = (st.st_dev, st.st_ino)
        with _HELD_LOCK:
            if key in _HELD:
                os.close(fd)
                _HELD[key][1] += 1
            elif try_lock(fd):
                _HELD[key] = [fd, 1]
            else:
                os.close(fd)
                raise PortInUseError(self.port, holder(self.port))
        self._key = key

    def release(self) -> None:
        """Release the lock (if held; the device's lock itself once no lock of this process holds it)."""
        if self._key is None:
            return
        key, self._key = self._key, None
        with _HELD_LOCK:
            entry = _HELD[key]
            entry[1] -= 1
            if entry[1] == 0:
                del _HELD[key]
                os.close(entry[0])
