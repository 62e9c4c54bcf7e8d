"""Serial event markers for lab recorders (EEG, EMG, force plates), over pyserial.

A marker is one byte code per event (strike commanded, strike start, hit, miss, character
switch, supervisor mark), optionally followed by a reset byte after a pulse width, as trigger
boxes that turn bytes into TTL levels expect. :meth:`Trigger.send` only enqueues: a writer
thread does the I/O, so the frame loop never waits for the port, even a blocked one. Each
marker's request and send times (the trigger's clock, seconds) are kept as a :class:`Marker`
for the session log (:meth:`Trigger.markers`, or the ``on_sent`` callback).

Unplugging survives, as the keypad's reader does: when a write to a port the trigger opened
itself fails, the writer closes it, reopens the same path (a USB adapter that comes back under
the same name or udev symlink) and tries that marker once more; while the port is missing it
retries every ``retry_s`` seconds and markers fail (counted, with the reason) until it is back.

Rig-file fields this module expects (table ``[devices.trigger]``): ``port`` (a device path such as
``"/dev/ttyUSB0"`` or a pyserial URL: ``"loop://"``, ``"socket://host:port"``), ``baudrate``
(default 115200), ``xonxoff`` / ``rtscts`` (flow control, default false), ``pulse_s`` (optional; seconds before ``reset_code`` is sent), ``reset_code``
(default 0), ``[devices.trigger.codes]``: event name -> byte 0..255 (defaults :data:`DEFAULT_CODES`).
"""

from __future__ import annotations

import enum
import logging
import os
import queue
import socket
import threading
import time
from dataclasses import dataclass
from typing import Callable, Mapping
from urllib.parse import urlsplit

import serial

log = logging.getLogger("vrfighter.trigger")


class TriggerEvent(enum.Enum):
    """The events a recorder is told about."""

    STRIKE_COMMANDED = "strike_commanded"   # the supervisor or the fighter decided to strike
    STRIKE_START = "strike_start"           # the strike's motion began on screen
    HIT = "hit"                             # the strike reached the user's head target
    MISS = "miss"                           # the user evaded
    CHARACTER_SWITCH = "character_switch"
    MARK = "mark"                           # a supervisor's mark


DEFAULT_CODES: Mapping[TriggerEvent, int] = {
    TriggerEvent.STRIKE_COMMANDED: 1, TriggerEvent.STRIKE_START: 2, TriggerEvent.HIT: 3,
    TriggerEvent.MISS: 4, TriggerEvent.CHARACTER_SWITCH: 5, TriggerEvent.MARK: 6,
}


class TriggerError(Exception):
    """The port cannot be opened, or the trigger's settings are wrong; the message says which."""


@dataclass(frozen=True)
class Marker:
    """One marker: the event, its byte, when it was asked for and when it left (seconds).

    ``sent_s`` is taken after the write (and the drain, if enabled) returned; ``None`` with
    ``error`` set when the write failed. ``reset_s``: when the reset byte went out, if any.
    """

    event: TriggerEvent
    code: int
    requested_s: float
    sent_s: float | None
    reset_s: float | None = None
    error: str | None = None

    @property
    def delay_s(self) -> float | None:
        """Seconds between the request and the send, or ``None`` if not sent."""
        return None if self.sent_s is None else self.sent_s - self.requested_s


def _byte(value, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 255:
        raise TriggerError(f"{where}: {value!r} is not a byte (an integer 0..255)")
    return value


def parse_codes(table: Mapping[str, int], where: str = "[devices.trigger.codes]") -> dict[TriggerEvent, int]:
    """The rig file's code table (event name -> byte) over :data:`DEFAULT_CODES`.

    Raises :class:`TriggerError` naming the entry for unknown events or values that are not bytes.
    """
    codes = dict(DEFAULT_CODES)
    names = ", ".join(e.value for e in TriggerEvent)
    for name, value in table.items():
        try:
            event = TriggerEvent(str(name).lower())
        except ValueError:
            raise TriggerError(f"{where} {name}: unknown event (one of {names})") from None
        codes[event] = _byte(value, f"{where} {name}")
    return codes


def permission_help(port: str) -> str:
    """What to do when ``port`` exists but cannot be opened by this user."""
    return (f"permission denied on {port}: add yourself to the port's group "
            "(sudo usermod -aG dialout $USER, then log in again)")


def open_port(url: str, baudrate: int = 115200, write_timeout_s: float | None = 1.0,
              xonxoff: bool = False, rtscts: bool = False):
    """Open ``url`` (device path or pyserial URL) with pyserial; raises :class:`TriggerError`.

    ``write_timeout_s``: seconds a write may block (``None``: forever); ``xonxoff``/``rtscts``:
    software / hardware flow control, for recorders that use it.
    """
    try:
        return serial.serial_for_url(url, baudrate=baudrate, timeout=0, write_timeout=write_timeout_s,
                                     xonxoff=xonxoff, rtscts=rtscts)
    except serial.SerialException as err:
        text = str(err)
        if "Permission denied" in text or "[Errno 13]" in text:
            raise TriggerError(permission_help(url)) from None
        raise TriggerError(f"cannot open trigger port {url}: {text}") from None
    except ValueError as err:
        raise TriggerError(f"trigger port {url}: {err}") from None


_STOP = object()


class Trigger:
    """Event markers on a serial port, written by a queue thread.

    ``port``: a device path or pyserial URL (opened here, closed by :meth:`close`), or an open
    Serial-like object (``write``, ``flush``; left open). ``codes``: event -> byte; ``pulse_s``:
    if set, ``reset_code`` follows each code after that many seconds. ``drain``: wait for the
    byte to leave the OS buffer (``tcdrain``) before taking the send time. ``max_pending``:
    markers queued beyond this are dropped (counted in ``dropped``), never blocking the caller.
    ``on_sent``: called on the writer thread with each :class:`Marker`. ``clock``: seconds.
    """

    def __init__(self, port, *, codes: Mapping[TriggerEvent, int] | None = None,
                 pulse_s: float | None = None, reset_code: int = 0, baudrate: int = 115200,
                 write_timeout_s: float | None = 1.0, xonxoff: bool = False, rtscts: bool = False,
                 drain: bool = True, max_pending: int = 1024,
                 on_sent: Callable[[Marker], None] | None = None,
                 clock: Callable[[], float] = time.perf_counter, retry_s: float = 1.0):
        self.codes = {event: _byte(code, f"code of {event.value}")
                      for event, code in (codes if codes is not None else DEFAULT_CODES).items()}
        self.reset_code = _byte(reset_code, "reset_code")
        if pulse_s is not None:
            if not 0 < pulse_s <= 1:
                raise TriggerError(f"pulse_s {pulse_s!r}: a pulse width in seconds, 0 < pulse_s <= 1")
            clash = [e.value for e, c in self.codes.items() if c == self.reset_code]
            if clash:
                raise TriggerError(f"code {self.reset_code} of {', '.join(clash)} equals the reset "
                                   "code: the recorder would see no pulse")
        self.pulse_s = pulse_s
        self.drain = drain
        self.on_sent = on_sent
        self.clock = clock
        self.retry_s = retry_s
        self.reconnects = 0
        self.last_error: str | None = None
        self._open_args = (baudrate, write_timeout_s, xonxoff, rtscts)
        self._next_retry = 0.0
        if isinstance(port, str):
            self.url = port
            self.port = open_port(port, *self._open_args)
            self._owns_port = True
        else:
            self.url = getattr(port, "port", None) or repr(port)
            self.port = port
            self._owns_port = False
        self._queue: queue.Queue = queue.Queue(maxsize=max_pending)
        self._done: queue.SimpleQueue[Marker] = queue.SimpleQueue()
        self._abort = threading.Event()
        self.dropped = 0
        self.failed = 0
        self._failing = False
        self._thread = threading.Thread(target=self._run, name="trigger-writer", daemon=True)
        self._thread.start()

    def send(self, event: TriggerEvent, time_s: float | None = None) -> bool:
        """Queue ``event``'s marker; ``time_s`` is when it happened (default: now, seconds).

        Returns at once: ``True`` if queued, ``False`` if the trigger is closed, the event has
        no code, or the queue is full (a blocked port), in which case the marker is dropped.
        """
        code = self.codes.get(event)
        if code is None or self._abort.is_set():
            return False
        requested = self.clock() if time_s is None else time_s
        try:
            self._queue.put_nowait((event, code, requested))
        except queue.Full:
            if self.dropped == 0:
                log.warning("trigger: %s is not taking bytes; dropping markers", self.url)
            self.dropped += 1
            return False
        return True

    @property
    def pending(self) -> int:
        """Markers queued and not yet written."""
        return self._queue.qsize()

    def markers(self) -> list[Marker]:
        """Markers written (or failed) since the last call, in send order; never blocks."""
        out = []
        while True:
            try:
                out.append(self._done.get_nowait())
            except queue.Empty:
                return out

    @property
    def connected(self) -> bool:
        """False while an owned port is unplugged and being retried."""
        return self.port is not None

    def _write(self, code: int) -> float:
        if self.port is None:
            raise TriggerError(f"trigger port {self.url} is not connected ({self.last_error})")
        self.port.write(bytes([code]))
        if self.drain:
            self.port.flush()
        return self.clock()

    def _disconnect(self, err: BaseException) -> None:
        """Close an owned port after a failure (it is reopened by :meth:`_reopen`)."""
        self.last_error = str(err) or type(err).__name__
        if not self._owns_port or self.port is None:
            return
        try:
            self.port.close()
        except Exception:  # noqa: BLE001 - a dead port may fail to close, too
            pass
        self.port = None
        self._next_retry = 0.0
        log.warning("trigger: lost %s (%s); reopening every %g s", self.url, self.last_error,
                    self.retry_s)

    def _reopen(self) -> bool:
        """Open the owned port again if it is closed and a retry is due; True when open."""
        if self.port is not None:
            return True
        now = time.monotonic()
        if not self._owns_port or now < self._next_retry:
            return False
        try:
            self.port = open_port(self.url, *self._open_args)
        except TriggerError as err:
            self.last_error = str(err)
            self._next_retry = now + self.retry_s
            return False
        self.reconnects += 1
        log.warning("trigger: %s reopened", self.url)
        return True

    def _pulse(self, code: int) -> tuple[float, float | None]:
        sent = self._write(code)
        reset = None
        if self.pulse_s is not None:
            time.sleep(max(0.0, sent + self.pulse_s - self.clock()))
            reset = self._write(self.reset_code)
        return sent, reset

    def _run(self) -> None:
        while True:
            waiting = self.port is None and self._owns_port
            try:
                item = self._queue.get(timeout=self.retry_s if waiting else None)
            except queue.Empty:
                self._reopen()
                continue
            if item is _STOP:
                return
            if self._abort.is_set():
                continue
            event, code, requested = item
            try:
                try:
                    self._reopen()
                    sent, reset = self._pulse(code)
                except Exception as first:  # noqa: BLE001 - unplugged? reopen and try once more
                    if not self._owns_port:
                        raise
                    self._disconnect(first)
                    if not self._reopen():
                        raise
                    sent, reset = self._pulse(code)
                marker = Marker(event, code, requested, sent, reset)
                if self._failing:
                    log.warning("trigger: %s writes again", self.url)
                self._failing = False
            except Exception as err:  # the writer outlives any port failure (loop:// raises queue.Full)
                self.failed += 1
                marker = Marker(event, code, requested, None, None, str(err) or type(err).__name__)
                if not self._failing:
                    log.warning("trigger: write to %s failed (%s); markers are being lost",
                                self.url, marker.error)
                self._failing = True
            log.debug("trigger: %s code %d requested %.6f sent %s", event.value, code,
                      requested, marker.sent_s)
            self._done.put(marker)
            if self.on_sent is not None:
                try:
                    self.on_sent(marker)
                except Exception:
                    log.exception("trigger: on_sent callback failed")

    def close(self, timeout_s: float = 1.0) -> int:
        """Write what is queued (up to ``timeout_s`` seconds), stop, close an owned port.

        Returns how many markers were not sent (a port still blocked after the timeout: its
        writer is abandoned and the port left open rather than closed under it).
        """
        if not self._thread.is_alive():
            return 0
        try:
            self._queue.put(_STOP, timeout=timeout_s)
        except queue.Full:
            pass
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            unsent = self._queue.qsize() + 1
            self._abort.set()
            cancel = getattr(self.port, "cancel_write", None)
            if cancel is not None:
                try:
                    cancel()
                except Exception:
                    pass
            self._thread.join(0.2)
            log.warning("trigger: %s blocked at close; %d markers not sent", self.url, unsent)
            if self._thread.is_alive():
                return unsent
        else:
            unsent = 0
        if self._owns_port and self.port is not None:
            try:
                self.port.close()
            except Exception:
                pass
        return unsent

    def __enter__(self) -> "Trigger":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def trigger_from_config(config: Mapping, **overrides) -> Trigger:
    """An open :class:`Trigger` from the rig file's ``[devices.trigger]`` table (see module doc)."""
    if "port" not in config:
        raise TriggerError("[devices.trigger] port is not set (a device path or a URL such as loop://)")
    kwargs = dict(codes=parse_codes(config.get("codes", {})), pulse_s=config.get("pulse_s"),
                  reset_code=config.get("reset_code", 0), baudrate=int(config.get("baudrate", 115200)),
                  xonxoff=bool(config.get("xonxoff", False)), rtscts=bool(config.get("rtscts", False)))
    kwargs.update(overrides)
    return Trigger(str(config["port"]), **kwargs)


def list_serial_ports() -> list[dict]:
    """The serial ports the OS reports: ``{"port", "description", "hwid"}`` each."""
    from serial.tools import list_ports
    return [{"port": p.device, "description": p.description, "hwid": p.hwid}
            for p in list_ports.comports()]


def probe(config: Mapping | None, connect_timeout_s: float = 0.5) -> tuple[bool, str]:
    """Is the rig file's ``[devices.trigger]`` port there, without opening it (which may reset a box)?

    Device paths: exists and is readable/writable; ``socket://``: a TCP connection is accepted;
    ``loop://``: always. Returns ``(found, one-line reason)``.
    """
    if not config:
        return False, "not in use (no enabled [devices.trigger] in the rig file)"
    try:
        parse_codes(config.get("codes", {}))
    except TriggerError as err:
        return False, str(err)
    port = str(config.get("port", ""))
    if not port:
        return False, "[devices.trigger] port is not set"
    if "://" not in port:
        if not os.path.exists(port):
            return False, f"serial port {port} does not exist"
        if not os.access(port, os.R_OK | os.W_OK):
            return False, permission_help(port)
        return True, f"serial port {port}"
    parts = urlsplit(port)
    if parts.scheme == "loop":
        return True, "loop:// (loopback, for tests)"
    if parts.scheme == "socket":
        try:
            with socket.create_connection((parts.hostname, parts.port), timeout=connect_timeout_s):
                pass
        except (OSError, TypeError, ValueError) as err:
            return False, f"{port}: no TCP listener ({err})"
        return True, f"{port} accepts connections"
    return True, f"{port} (not checked before opening)"
