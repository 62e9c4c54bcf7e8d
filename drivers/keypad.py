"""The supervisor's USB HID keypad (or keyboard), over hidapi: key reports -> supervisor commands.

Two layers:

- pure: :class:`BootKeyboardDecoder` turns boot-protocol keyboard reports (modifier byte,
  reserved byte, up to six key usages of the HID keyboard page 0x07) into key-down / key-up /
  typematic-repeat :class:`KeyEvent`; :func:`parse_key_map` reads the rig file's key table into
  bindings ``usage -> (Command, argument)``; :func:`commands_for` maps events to commands;
- a thin shell: :class:`Keypad` runs a reader thread that opens the device (by path, or by
  vendor/product id), reads reports, and queues :class:`SupervisorCommand` for the frame loop
  (:meth:`Keypad.poll`). An unplugged or absent device is retried every ``retry_s`` seconds with
  one log line per loss, never an exception in the rig.

Rig-file fields this module expects (table ``[devices.keypad]``): ``path`` (hidapi path, e.g.
``"1-2:1.0"`` for the libusb backend or ``"/dev/hidraw3"`` for hidraw) or ``vendor_id`` +
``product_id`` (+ optional ``serial``); ``backend = "libusb" | "hidraw"`` (default libusb: the
keypad is taken from the kernel, so its keys do not also type into the rig's window);
``report_id`` (only for keyboards whose reports carry one); ``repeat_delay_s`` (default 0.5),
``repeat_interval_s`` (0.25); ``[devices.keypad.keys]``: key name or ``"0x5c"`` -> command, e.g.
``KP_4 = "left_punch"``, ``"1" = "select_character 1"`` (see :data:`KEY_NAMES`, :class:`Command`).
"""

from __future__ import annotations

import enum
import logging
import queue
import threading
import time
from dataclasses import dataclass
from typing import Callable, Iterable, Mapping, Sequence

log = logging.getLogger("vrfighter.keypad")

#: Key array values meaning "too many keys / error", not keys (HID usage tables, keyboard page).
ERROR_USAGES = frozenset({0x01, 0x02, 0x03})
#: Modifier bit i of byte 0 is reported as usage 0xE0 + i (left ctrl ... right GUI).
MODIFIER_BASE = 0xE0


class Command(enum.Enum):
    """What the supervisor can tell the fighter and the rig."""

    LEFT_PUNCH = "left_punch"
    RIGHT_PUNCH = "right_punch"
    LEFT_KICK = "left_kick"
    RIGHT_KICK = "right_kick"
    NEXT_CHARACTER = "next_character"
    PREVIOUS_CHARACTER = "previous_character"
    SELECT_CHARACTER = "select_character"   # argument: character number, 1-based
    TOGGLE_FOLLOW = "toggle_follow"         # the fighter keeps facing / following the user, or not
    TOGGLE_PAUSE = "toggle_pause"
    MARK = "mark"                           # a researcher's marker in the session log (and trigger)
    RESET_POSITION = "reset_position"       # the fighter back to its start position
    QUIT = "quit"                           # end the session


class KeyMapError(ValueError):
    """A bad entry in the rig file's key table; the message names the entry."""


def _key_names() -> dict[str, int]:
    names = {chr(ord("A") + i): 0x04 + i for i in range(26)}
    names.update({str(d): 0x1E + d - 1 for d in range(1, 10)})
    names["0"] = 0x27
    names.update(ENTER=0x28, ESCAPE=0x29, BACKSPACE=0x2A, TAB=0x2B, SPACE=0x2C, MINUS=0x2D,
                 EQUAL=0x2E, CAPS_LOCK=0x39, PRINT_SCREEN=0x46, SCROLL_LOCK=0x47, PAUSE=0x48,
                 INSERT=0x49, HOME=0x4A, PAGE_UP=0x4B, DELETE=0x4C, END=0x4D, PAGE_DOWN=0x4E,
                 RIGHT=0x4F, LEFT=0x50, DOWN=0x51, UP=0x52, NUM_LOCK=0x53, KP_SLASH=0x54,
                 KP_ASTERISK=0x55, KP_MINUS=0x56, KP_PLUS=0x57, KP_ENTER=0x58, KP_0=0x62,
                 KP_DOT=0x63)
    names.update({f"F{n}": 0x3A + n - 1 for n in range(1, 13)})
    names.update({f"KP_{d}": 0x59 + d - 1 for d in range(1, 10)})
    for i, name in enumerate(("LEFT_CTRL", "LEFT_SHIFT", "LEFT_ALT", "LEFT_GUI",
                              "RIGHT_CTRL", "RIGHT_SHIFT", "RIGHT_ALT", "RIGHT_GUI")):
        names[name] = MODIFIER_BASE + i
    return names


#: Key names accepted in the rig file -> HID usage (keyboard/keypad page 0x07).
KEY_NAMES: dict[str, int] = _key_names()
USAGE_NAMES: dict[int, str] = {usage: name for name, usage in KEY_NAMES.items()}

Binding = tuple[Command, "int | None"]


def _default_key_map() -> dict[int, Binding]:
    keys = {
        # numeric keypad: the supervisor's usual device
        "KP_4": "left_punch", "KP_6": "right_punch", "KP_1": "left_kick", "KP_3": "right_kick",
        "KP_PLUS": "next_character", "KP_MINUS": "previous_character",
        "KP_ENTER": "toggle_follow", "KP_0": "toggle_pause", "KP_DOT": "mark", "KP_5": "reset_position",
        # a plain keyboard
        "A": "left_punch", "D": "right_punch", "Z": "left_kick", "C": "right_kick",
        "PAGE_DOWN": "next_character", "PAGE_UP": "previous_character",
        "F": "toggle_follow", "SPACE": "toggle_pause", "M": "mark", "R": "reset_position", "Q": "quit",
    }
    keys.update({str(n): f"select_character {n}" for n in range(1, 10)})
    return parse_key_map(keys)


def parse_binding(text: str, where: str = "key table") -> Binding:
    """``"left_punch"`` or ``"select_character 3"`` -> ``(Command, argument or None)``."""
    parts = str(text).split()
    values = ", ".join(c.value for c in Command)
    if not parts:
        raise KeyMapError(f"{where}: empty command (one of {values})")
    try:
        command = Command(parts[0].lower())
    except ValueError:
        raise KeyMapError(f"{where}: unknown command {parts[0]!r} (one of {values})") from None
    if command is Command.SELECT_CHARACTER:
        if len(parts) != 2 or not parts[1].isdigit() or int(parts[1]) < 1:
            raise KeyMapError(f"{where}: select_character needs a character number >= 1, "
                              f"e.g. \"select_character 2\", got {text!r}")
        return command, int(parts[1])
    if len(parts) != 1:
        raise KeyMapError(f"{where}: {command.value} takes no argument, got {text!r}")
    return command, None


def parse_key(name: str, where: str = "key table") -> int:
    """A key name from :data:`KEY_NAMES` (case-insensitive) or a usage ``"0x5c"`` -> usage."""
    key = str(name).strip()
    usage = KEY_NAMES.get(key.upper())
    if usage is not None:
        return usage
    if key.lower().startswith("0x"):
        try:
            usage = int(key, 16)
        except ValueError:
            usage = -1
        if 0x04 <= usage <= 0xE7:
            return usage
        raise KeyMapError(f"{where}: usage {key!r} is not a key (0x04..0xE7)")
    raise KeyMapError(f"{where}: unknown key {key!r} (a name like KP_4, A, 1, SPACE, F1, or a "
                      "HID usage like \"0x5c\")")


def parse_key_map(table: Mapping[str, str], where: str = "[devices.keypad.keys]") -> dict[int, Binding]:
    """The rig file's key table (key -> command text) as ``{usage: (Command, argument)}``.

    Raises :class:`KeyMapError` naming the entry; two names for one key are an error.
    """
    bindings: dict[int, Binding] = {}
    seen: dict[int, str] = {}
    for key, text in table.items():
        entry = f"{where} {key}"
        usage = parse_key(key, entry)
        if usage in seen:
            raise KeyMapError(f"{entry}: same key as {seen[usage]!r}")
        seen[usage] = key
        bindings[usage] = parse_binding(text, entry)
    return bindings


DEFAULT_KEY_MAP: Mapping[int, Binding] = _default_key_map()
#: Commands that repeat while their key is held (typematic); the strikes do not.
DEFAULT_REPEATABLE = frozenset({Command.NEXT_CHARACTER, Command.PREVIOUS_CHARACTER})


@dataclass(frozen=True)
class KeyEvent:
    """A key went down (``down``), up (not ``down``), or repeated while held (``repeat``).

    ``usage``: HID keyboard-page usage; ``time_s``: the reader's clock, seconds.
    """

    usage: int
    down: bool
    repeat: bool
    time_s: float

    @property
    def name(self) -> str:
        """The key's name from :data:`KEY_NAMES`, or its usage in hex."""
        return USAGE_NAMES.get(self.usage, f"0x{self.usage:02x}")


@dataclass(frozen=True)
class SupervisorCommand:
    """A command from the keypad: what, its argument, which key, when (seconds), repeated or not."""

    command: Command
    argument: int | None
    usage: int
    time_s: float
    repeat: bool = False


class BootKeyboardDecoder:
    """Boot-protocol keyboard reports -> :class:`KeyEvent`, with optional typematic repeat.

    ``report_id``: when the device numbers its reports, only that id is decoded (and stripped).
    ``repeat_delay_s`` (``None``: no repeat) and ``repeat_interval_s``: the last key pressed
    repeats after the delay, then every interval, as a PC keyboard does. Reports identical to the
    previous one (keyboards that resend while a key is held) produce nothing.
    """

    def __init__(self, report_id: int | None = None, repeat_delay_s: float | None = 0.5,
                 repeat_interval_s: float = 0.25):
        self.report_id = report_id
        self.repeat_delay_s = repeat_delay_s
        self.repeat_interval_s = repeat_interval_s
        self.held: tuple[int, ...] = ()
        self._repeat_usage: int | None = None
        self._repeat_at: float | None = None
        self.ignored_reports = 0

    def feed(self, report: Sequence[int], time_s: float) -> list[KeyEvent]:
        """Decode one report read at ``time_s`` (seconds): key-ups first, then key-downs."""
        data = list(report)
        if self.report_id is not None:
            if not data or data[0] != self.report_id:
                self.ignored_reports += 1
                return []
            data = data[1:]
        if len(data) < 3:
            self.ignored_reports += 1
            return []
        keys = [k for k in data[2:8] if k]
        if any(k in ERROR_USAGES for k in keys):
            self.ignored_reports += 1  # phantom state: too many keys; keep the last good state
            return []
        modifiers = [MODIFIER_BASE + bit for bit in range(8) if data[0] & (1 << bit)]
        now = tuple(dict.fromkeys(modifiers + keys))
        ups = [u for u in self.held if u not in now]
        downs = [u for u in now if u not in self.held]
        self.held = now
        events = [KeyEvent(u, False, False, time_s) for u in ups]
        events += [KeyEvent(u, True, False, time_s) for u in downs]
        if self._repeat_usage is not None and self._repeat_usage not in now:
            self._repeat_usage = self._repeat_at = None
        pressed = [u for u in downs if u < MODIFIER_BASE]
        if pressed and self.repeat_delay_s is not None:
            self._repeat_usage = pressed[-1]
            self._repeat_at = time_s + self.repeat_delay_s
        return events

    def next_repeat_s(self) -> float | None:
        """When the next typematic repeat is due (seconds, the reader's clock), or ``None``."""
        return self._repeat_at

    def due(self, time_s: float) -> list[KeyEvent]:
        """The repeat due at ``time_s`` (at most one; a late reader does not get a burst)."""
        if self._repeat_at is None or time_s < self._repeat_at:
            return []
        self._repeat_at += self.repeat_interval_s
        if self._repeat_at <= time_s:
            self._repeat_at = time_s + self.repeat_interval_s
        return [KeyEvent(self._repeat_usage, True, True, time_s)]

    def release_all(self, time_s: float) -> list[KeyEvent]:
        """Key-ups for every held key (the device went away); the decoder starts afresh."""
        events = [KeyEvent(u, False, False, time_s) for u in self.held]
        self.held = ()
        self._repeat_usage = self._repeat_at = None
        return events


def commands_for(events: Iterable[KeyEvent], key_map: Mapping[int, Binding] = DEFAULT_KEY_MAP,
                 repeatable: frozenset = DEFAULT_REPEATABLE) -> list[SupervisorCommand]:
    """Commands for the key-downs in ``events``; repeats count only for ``repeatable`` commands."""
    out = []
    for event in events:
        if not event.down or event.usage not in key_map:
            continue
        command, argument = key_map[event.usage]
        if event.repeat and command not in repeatable:
            continue
        out.append(SupervisorCommand(command, argument, event.usage, event.time_s, event.repeat))
    return out


# ---- the hidapi shell -------------------------------------------------------------------------

def _hid_module(backend: str):
    if backend == "hidraw":
        import hidraw
        return hidraw
    if backend == "libusb":
        import hid
        return hid
    raise ValueError(f"keypad backend {backend!r}: use \"libusb\" or \"hidraw\"")


def udev_rule(vendor_id: int, product_id: int, backend: str = "libusb") -> str:
    """The udev rule line giving every user access to the keypad through ``backend``."""
    if backend == "hidraw":
        return (f'KERNEL=="hidraw*", ATTRS{{idVendor}}=="{vendor_id:04x}", '
                f'ATTRS{{idProduct}}=="{product_id:04x}", MODE="0666"')
    return (f'SUBSYSTEM=="usb", ATTR{{idVendor}}=="{vendor_id:04x}", '
            f'ATTR{{idProduct}}=="{product_id:04x}", MODE="0666"')


def hid_opener(*, path: str | bytes | None = None, vendor_id: int | None = None,
               product_id: int | None = None, serial: str | None = None,
               backend: str = "libusb") -> Callable[[], object]:
    """A function that opens the keypad with hidapi and returns the open ``hid.device``.

    By ``path`` if given, else by ``vendor_id``/``product_id`` (+ ``serial``). The returned
    function raises :class:`OSError` (hidapi's ``open failed``) while the device is absent.
    """
    if path is None and (vendor_id is None or product_id is None):
        raise ValueError("keypad: give path, or vendor_id and product_id")
    module = _hid_module(backend)

    def open_device():
        device = module.device()
        if path is not None:
            device.open_path(path.encode() if isinstance(path, str) else path)
        else:
            device.open(vendor_id, product_id, serial)
        return device

    return open_device


class Keypad:
    """The supervisor keypad: a reader thread feeding a queue of :class:`SupervisorCommand`.

    ``open_device``: a function returning an open device with hidapi's interface
    (``read(max_length, timeout_ms) -> list[int]``, ``close()``), raising :class:`OSError`
    while it is absent (see :func:`hid_opener`); tests inject one. ``key_map``/``repeatable``:
    see :func:`parse_key_map`, :data:`DEFAULT_REPEATABLE`. ``on_command``: optional callback,
    called on the reader thread. ``retry_s``: seconds between reopen attempts; ``read_timeout_s``:
    longest blocking read (bounds :meth:`stop`'s latency). ``clock``: seconds, monotonic.
    """

    def __init__(self, open_device: Callable[[], object], *, name: str = "keypad",
                 key_map: Mapping[int, Binding] = DEFAULT_KEY_MAP,
                 repeatable: frozenset = DEFAULT_REPEATABLE, report_id: int | None = None,
                 repeat_delay_s: float | None = 0.5, repeat_interval_s: float = 0.25,
                 retry_s: float = 1.0, read_timeout_s: float = 0.05, report_size: int = 64,
                 on_command: Callable[[SupervisorCommand], None] | None = None,
                 clock: Callable[[], float] = time.monotonic):
        self.name = name
        self.key_map = dict(key_map)
        self.repeatable = frozenset(repeatable)
        self.decoder = BootKeyboardDecoder(report_id, repeat_delay_s, repeat_interval_s)
        self.retry_s = retry_s
        self.read_timeout_s = read_timeout_s
        self.report_size = report_size
        self.on_command = on_command
        self.clock = clock
        self._open_device = open_device
        self._queue: queue.SimpleQueue[SupervisorCommand] = queue.SimpleQueue()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._connected = threading.Event()
        self._attempted = threading.Event()
        self.connects = 0
        self.losses = 0
        self.last_error: str | None = None

    @property
    def connected(self) -> bool:
        """Whether the device is open right now."""
        return self._connected.is_set()

    def wait_connected(self, timeout_s: float) -> bool:
        """Block up to ``timeout_s`` seconds for the device to be open; returns :attr:`connected`."""
        return self._connected.wait(timeout_s)

    def wait_first_attempt(self, timeout_s: float) -> bool:
        """Block up to ``timeout_s`` seconds until the reader has tried to open the device once;
        returns :attr:`connected` (so the caller learns at once whether the keypad is there)."""
        self._attempted.wait(timeout_s)
        return self.connected

    def start(self) -> "Keypad":
        """Start the reader thread (idempotent); returns ``self``."""
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name=f"{self.name}-reader", daemon=True)
            self._thread.start()
        return self

    def stop(self, timeout_s: float = 1.0) -> None:
        """Stop the reader thread and close the device (waits up to ``timeout_s`` seconds)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None

    def poll(self) -> list[SupervisorCommand]:
        """Every command queued since the last call, oldest first; never blocks."""
        out = []
        while True:
            try:
                out.append(self._queue.get_nowait())
            except queue.Empty:
                return out

    def __enter__(self) -> "Keypad":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def _dispatch(self, events: list[KeyEvent]) -> None:
        for command in commands_for(events, self.key_map, self.repeatable):
            self._queue.put(command)
            if self.on_command is not None:
                try:
                    self.on_command(command)
                except Exception:  # a faulty callback must not stop the keypad
                    log.exception("keypad: on_command callback failed")

    def _run(self) -> None:
        device = None
        reported = False  # one log line per loss, not one per retry
        while not self._stop.is_set():
            if device is None:
                try:
                    device = self._open_device()
                except (OSError, ValueError) as err:
                    self.last_error = str(err) or type(err).__name__
                    self._attempted.set()
                    if not reported:
                        log.warning("keypad: %s not available (%s); retrying every %g s",
                                    self.name, self.last_error, self.retry_s)
                        reported = True
                    self._stop.wait(self.retry_s)
                    continue
                self.connects += 1
                if reported:
                    log.warning("keypad: %s connected again", self.name)
                reported = False
                self._connected.set()
                self._attempted.set()
            timeout_s = self.read_timeout_s
            due = self.decoder.next_repeat_s()
            if due is not None:
                timeout_s = min(timeout_s, max(0.0, due - self.clock()))
            try:
                report = device.read(self.report_size, max(1, int(timeout_s * 1000)))
            except (OSError, ValueError) as err:
                self.losses += 1
                self.last_error = str(err) or type(err).__name__
                log.warning("keypad: lost %s (%s); retrying every %g s",
                            self.name, self.last_error, self.retry_s)
                reported = True
                self._connected.clear()
                self._close(device)
                device = None
                self._dispatch(self.decoder.release_all(self.clock()))
                continue
            now = self.clock()
            events = self.decoder.feed(report, now) if report else []
            self._dispatch(events + self.decoder.due(now))
        if device is not None:
            self._close(device)
        self._connected.clear()

    @staticmethod
    def _close(device) -> None:
        try:
            device.close()
        except Exception:
            pass


def keypad_from_config(config: Mapping, open_device: Callable[[], object] | None = None,
                       **overrides) -> Keypad:
    """A (not started) :class:`Keypad` from the rig file's ``[devices.keypad]`` table (see module doc).

    ``open_device`` replaces the hidapi opener (tests); ``overrides`` go to :class:`Keypad`.
    Raises :class:`KeyMapError` / :class:`ValueError` naming the bad field.
    """
    opener = open_device or hid_opener(
        path=config.get("path"), vendor_id=config.get("vendor_id"),
        product_id=config.get("product_id"), serial=config.get("serial"),
        backend=config.get("backend", "libusb"))
    key_map = parse_key_map(config["keys"]) if "keys" in config else DEFAULT_KEY_MAP
    name = config.get("path") or f"{config.get('vendor_id', 0):04x}:{config.get('product_id', 0):04x}"
    kwargs = dict(name=f"keypad {name}", key_map=key_map, report_id=config.get("report_id"),
                  repeat_delay_s=config.get("repeat_delay_s", 0.5),
                  repeat_interval_s=config.get("repeat_interval_s", 0.25))
    kwargs.update(overrides)
    return Keypad(opener, **kwargs)


def list_hid_devices(backend: str = "libusb") -> list[dict]:
    """hidapi's view of the HID devices, each with ``keyboard`` (generic desktop keyboard/keypad).

    Paths are returned as text. An unusable hidapi backend gives an empty list.
    """
    module = _hid_module(backend)
    found = []
    for info in module.enumerate():
        path = info.get("path", b"")
        entry = {
            "path": path.decode(errors="replace") if isinstance(path, bytes) else str(path),
            "vendor_id": info.get("vendor_id", 0), "product_id": info.get("product_id", 0),
            "serial": info.get("serial_number") or "", "manufacturer": info.get("manufacturer_string") or "",
            "product": info.get("product_string") or "", "usage_page": info.get("usage_page", 0),
            "usage": info.get("usage", 0), "interface": info.get("interface_number", -1),
        }
        # generic desktop keyboard (1, 6) or keypad (1, 7); None when hidapi reports no usage
        page_usage = (entry["usage_page"], entry["usage"])
        entry["keyboard"] = page_usage in ((1, 6), (1, 7)) if entry["usage_page"] else None
        found.append(entry)
    return found


def probe(config: Mapping | None, hid_enumerate: Callable[[], list[dict]] | None = None) -> tuple[bool, str]:
    """Is the keypad that the rig file's ``[devices.keypad]`` table describes plugged in?

    Looks it up in hidapi's enumeration (``hid_enumerate`` for tests) without opening it.
    Returns ``(found, one-line reason)``.
    """
    if not config:
        return False, "not in use (no enabled [devices.keypad] in the rig file)"
    try:
        if "keys" in config:
            parse_key_map(config["keys"])
        backend = config.get("backend", "libusb")
        devices = hid_enumerate() if hid_enumerate is not None else list_hid_devices(backend)
    except (KeyMapError, ValueError, ImportError) as err:
        return False, str(err)
    path = config.get("path")
    if path is not None:
        match = [d for d in devices if d["path"] == str(path)]
        what = f"HID path {path}"
    elif config.get("vendor_id") is None or config.get("product_id") is None:
        return False, "[devices.keypad] needs path, or vendor_id and product_id"
    else:
        vid, pid = int(config["vendor_id"]), int(config["product_id"])
        match = [d for d in devices if d["vendor_id"] == vid and d["product_id"] == pid
                 and (not config.get("serial") or d["serial"] == config["serial"])]
        what = f"HID device {vid:04x}:{pid:04x}"
    if not match:
        return False, f"no {what} plugged in (will keep retrying)"
    first = match[0]
    label = " ".join(x for x in (first["manufacturer"], first["product"]) if x) or "unnamed"
    return True, f"{what}: {label} at {first['path']}"
