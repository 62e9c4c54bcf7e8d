"""The supervisor console: a status panel on the operator's terminal and a raw-key reader.

- :class:`ConsoleStatus` holds what the panel shows (tracker state and rate, head position,
  fighter state, character, modes, last strike: limb, clip, actor, search time, hit error or
  miss, recent messages); :class:`StatusBoard` keeps one up to date from the same events the
  session log gets (:meth:`StatusBoard.apply`), so the runtime feeds both from one place.
- :func:`render_status` turns a status into plain text (pure, testable);
  :func:`screen_update` wraps it in the ANSI sequences that redraw it in place.
- :class:`RateMeter`: arrivals per second over a sliding window (the tracker rate).
- :class:`KeyDecoder` splits terminal input into keys (escape sequences whole, across reads);
  :class:`KeyReader` puts the terminal in cbreak mode (no echo, no line buffering; Ctrl-C still
  signals the process, and is also bound to ``quit``), reads keys on a thread and feeds them to a
  :class:`vrfighter.runtime.app.commands.CommandBus`; the terminal is restored on :meth:`KeyReader.stop`. When
  the input is not a terminal (CI, a pipe, ``--headless`` under a test) it does nothing and
  says why (:attr:`KeyReader.skipped`).
"""

from __future__ import annotations

import collections
import math
import os
import select
import sys
import textwrap
import threading
from dataclasses import dataclass, field
from typing import Callable, Mapping, Sequence

from .commands import Binding, CommandBus, describe_key, terminal_key_map

PANEL_WIDTH = 78


@dataclass
class LastStrike:
    """The most recent strike as the panel shows it; ``result`` is ``"pending"``, ``"hit"`` or
    ``"miss"``."""

    strike: int | None = None
    limb: str = ""
    t: float | None = None
    clip: str | None = None
    actor: str | None = None
    search_ms: float | None = None
    fallback: bool = False
    result: str = "pending"
    error_m: float | None = None
    head_distance_m: float | None = None


@dataclass
class ConsoleStatus:
    """What the panel shows (None: not known yet)."""

    t: float = 0.0
    mode: str = ""
    tracker_status: str = "lost"
    tracker_rate_hz: float | None = None
    head_target: Sequence[float] | None = None
    fighter_state: str = ""
    character: str = ""
    follow: bool = True
    paused: bool = False
    distance_m: float | None = None
    frame_ms: float | None = None
    last_strike: LastStrike | None = None
    strikes: int = 0
    hits: int = 0
    misses: int = 0
    log_path: str = ""
    tracker_detail: str = ""     # rate, markers, the controller's st status, the ts2 delay
    tracker_alarm: str = ""      # while the tracker is silent: where we listen, likely causes
    messages: collections.deque = field(default_factory=lambda: collections.deque(maxlen=4))
    keys_help: str = ""


def _num(v: float | None, fmt: str, unit: str = "", none: str = "-") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return none
    return f"{v:{fmt}}{unit}"


def _vec(v) -> str:
    if v is None:
        return "-"
    return "(" + ", ".join(f"{float(x):+.3f}" for x in v) + ") m"


def keys_help(key_map: Mapping[str, Binding], width: int = PANEL_WIDTH) -> str:
    """``A left_punch  D right_punch ...`` for the panel's last lines (one name per command)."""
    seen: dict[str, str] = {}
    for seq, (name, arg) in key_map.items():
        text = name if arg is None else f"{name} {arg}"
        label = describe_key(seq)
        if text not in seen or (len(label) == 1 and label.isalpha() and not seen[text].isalpha()):
            seen[text] = label
    items = [f"{label} {text}" for text, label in seen.items() if not text.startswith("select_character")]
    numbered = sorted(int(t.split()[1]) for t in seen if t.startswith("select_character"))
    if numbered:
        items.append(f"{numbered[0]}-{numbered[-1]} character N" if len(numbered) > 1 else f"{numbered[0]} character")
    lines, line = [], ""
    for item in items:
        if line and len(line) + 2 + len(item) > width:
            lines.append(line)
            line = ""
        line = f"{line}  {item}" if line else item
    if line:
        lines.append(line)
    return "\n".join(lines)


def render_status(s: ConsoleStatus, width: int = PANEL_WIDTH) -> str:
    """The panel as plain text, ``width`` columns at most."""
    rule = "-" * width
    mode = "fixed" if not s.follow else "follow"
    tracker = s.tracker_status.upper() if s.tracker_status != "tracked" else "tracked"
    lines = [
        f"vrfighter {s.mode}  t={s.t:7.1f} s  frame {_num(s.frame_ms, '.1f', ' ms')}"
        + (f"  log {s.log_path}" if s.log_path else ""),
        rule,
        f"tracker   {tracker:<9} {_num(s.tracker_rate_hz, '5.1f', ' Hz')}   head {_vec(s.head_target)}",
    ]
    if s.tracker_detail:
        lines += textwrap.wrap(s.tracker_detail, width, initial_indent=" " * 10, subsequent_indent=" " * 10)
    if s.tracker_alarm:
        lines += textwrap.wrap(s.tracker_alarm, width, initial_indent="ALARM     ",
                               subsequent_indent="          ")
    lines += [
        f"fighter   {s.fighter_state or '-':<13} character {s.character or '-':<11} {mode}"
        + ("  PAUSED" if s.paused else "") + f"  distance {_num(s.distance_m, '.2f', ' m')}",
    ]
    ls = s.last_strike
    if ls is None:
        lines.append("last      no strike yet")
    else:
        if ls.result == "pending":
            outcome = "pending"
        elif ls.result == "hit":
            outcome = f"HIT  error {_num(None if ls.error_m is None else ls.error_m * 100, '.1f', ' cm')}"
        else:
            outcome = (f"MISS error {_num(None if ls.error_m is None else ls.error_m * 100, '.1f', ' cm')}, "
                       f"head {_num(None if ls.head_distance_m is None else ls.head_distance_m * 100, '.1f', ' cm')}")
        lines.append(f"last      #{ls.strike} {ls.limb:<10} {outcome}")
        lines.append(f"          clip {ls.clip or '-'}  actor {ls.actor or '-'}  search "
                     f"{_num(ls.search_ms, '.2f', ' ms')}" + ("  (fallback)" if ls.fallback else ""))
    lines.append(f"strikes   {s.strikes}: {s.hits} hits, {s.misses} misses")
    lines.append(rule)
    lines += list(s.messages)
    if s.keys_help:
        lines.append(rule)
        lines += s.keys_help.splitlines()
    return "\n".join(line[:width] for line in lines)


def screen_update(text: str) -> str:
    """ANSI: cursor home, each line followed by erase-to-end-of-line, then erase below."""
    return "\x1b[H" + "".join(line + "\x1b[K\r\n" for line in text.splitlines()) + "\x1b[J"


class StatusBoard:
    """A :class:`ConsoleStatus` kept current from session-log events (name, fields), frames
    (:meth:`frame`) and messages. Thread-safe enough for one writer and one drawer."""

    def __init__(self, status: ConsoleStatus | None = None):
        self.status = status or ConsoleStatus()

    def frame(self, *, t: float, tracker_status: str, head_target=None, fighter_state: str = "",
              character: str = "", follow: bool = True, paused: bool = False, distance_m: float | None = None,
              frame_ms: float | None = None, tracker_rate_hz: float | None = None) -> None:
        s = self.status
        s.t, s.tracker_status, s.head_target = t, str(getattr(tracker_status, "value", tracker_status)), head_target
        s.fighter_state = str(getattr(fighter_state, "value", fighter_state))
        s.character, s.follow, s.paused, s.distance_m = character, follow, paused, distance_m
        if frame_ms is not None:
            s.frame_ms = frame_ms
        if tracker_rate_hz is not None:
            s.tracker_rate_hz = tracker_rate_hz

    def message(self, text: str) -> None:
        self.status.messages.append(text)

    def apply(self, name: str, fields: Mapping) -> None:
        """Take one event as it goes to the session log."""
        s = self.status
        t = fields.get("t", s.t)
        if name == "strike_start":
            s.strikes += 1
            s.last_strike = LastStrike(fields.get("strike"), str(fields.get("limb", "")), t)
        elif name == "selection":
            ls = self._strike_for(fields)
            if ls is not None:
                ls.clip, ls.actor = fields.get("clip"), fields.get("actor")
                ls.search_ms, ls.fallback = fields.get("search_ms"), bool(fields.get("fallback", False))
        elif name in ("hit", "miss"):
            s.hits += name == "hit"
            s.misses += name == "miss"
            ls = self._strike_for(fields)
            if ls is not None:
                ls.result, ls.error_m, ls.head_distance_m = name, fields.get("error_m"), fields.get("head_distance_m")
        elif name == "command" and fields.get("accepted") is False:
            self.message(f"{t:7.1f} s  {fields.get('command')} refused: {fields.get('reason', '')}")
        elif name == "character":
            self.message(f"{t:7.1f} s  character {fields.get('previous', '?')} -> {fields.get('character')}")
        elif name == "tracker_silent":
            self.message(f"{t:7.1f} s  TRACKER SILENT on UDP port {fields.get('port')}")
        elif name == "tracker_back":
            self.message(f"{t:7.1f} s  tracker data back")
        elif name == "tracking_lost":
            self.message(f"{t:7.1f} s  TRACKING LOST")
        elif name == "tracking_reacquired":
            self.message(f"{t:7.1f} s  tracking " + ("acquired" if fields.get("first") else "reacquired"))

    def _strike_for(self, fields: Mapping) -> LastStrike | None:
        ls = self.status.last_strike
        if ls is None:
            return None
        if "strike" in fields and ls.strike is not None and fields["strike"] != ls.strike:
            return None      # a late result of an older strike: the panel shows the newest
        return ls

    def render(self, width: int = PANEL_WIDTH) -> str:
        return render_status(self.status, width)


class RateMeter:
    """Arrivals per second over the last ``window_s`` seconds (times passed in)."""

    def __init__(self, window_s: float = 1.0):
        self.window_s = window_s
        self._times: collections.deque[float] = collections.deque()

    def tick(self, t: float) -> None:
        self._times.append(t)
        self._trim(t)

    def rate(self, t: float) -> float:
        self._trim(t)
        if len(self._times) < 2:
            return 0.0
        span = self._times[-1] - self._times[0]
        return (len(self._times) - 1) / span if span > 0 else 0.0

    def _trim(self, t: float) -> None:
        while self._times and self._times[0] < t - self.window_s:
            self._times.popleft()


# ---------------------------------------------------------------------------------------------
# keys from a terminal

class KeyDecoder:
    """Terminal input -> keys: printable characters and control bytes one by one, CSI (``ESC [``
    ... final byte) and SS3 (``ESC O`` x) sequences whole, even when split across reads. A lone
    ESC is held until :meth:`flush` (the reader calls it when input pauses)."""

    def __init__(self):
        self._buf = ""

    def feed(self, text: str) -> list[str]:
        buf = self._buf + text
        keys: list[str] = []
        i = 0
        while i < len(buf):
            c = buf[i]
            if c != "\x1b":
                keys.append(c)
                i += 1
                continue
            if i + 1 >= len(buf):
                break                               # maybe the start of a sequence: wait
            n = buf[i + 1]
            if n == "[":
                j = i + 2
                while j < len(buf) and not ("\x40" <= buf[j] <= "\x7e"):
                    j += 1
                if j >= len(buf):
                    break                           # incomplete CSI
                keys.append(buf[i:j + 1])
                i = j + 1
            elif n == "O":
                if i + 2 >= len(buf):
                    break
                keys.append(buf[i:i + 3])
                i += 3
            else:
                keys.append("\x1b")                 # ESC then an ordinary key
                i += 1
        self._buf = buf[i:]
        return keys

    def flush(self) -> list[str]:
        """Whatever is held (a lone ESC, or a broken sequence as separate keys)."""
        held, self._buf = self._buf, ""
        return [held] if held == "\x1b" else list(held)


class KeyReader:
    """Reads keys from a terminal on a thread and queues their commands on ``bus``.

    ``fd``: the terminal (default stdin); ``key_map``: terminal sequence -> binding (default
    :func:`vrfighter.runtime.app.commands.terminal_key_map` of the rig file's default keys); ``on_key``:
    optional callback ``(key, binding or None)`` on the reader thread (e.g. the panel's
    message line for a free key). :meth:`start` returns False, and sets :attr:`skipped`, when
    ``fd`` is not a terminal.
    """

    def __init__(self, bus: CommandBus, key_map: Mapping[str, Binding] | None = None, fd: int | None = None,
                 on_key: Callable[[str, Binding | None], None] | None = None, poll_s: float = 0.05):
        self.bus = bus
        self.key_map = dict(key_map) if key_map is not None else terminal_key_map()
        self.fd = sys.stdin.fileno() if fd is None else fd
        self.on_key = on_key
        self.poll_s = poll_s
        self.skipped: str | None = None
        self.keys_read = 0
        self._saved = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._decoder = KeyDecoder()

    def start(self) -> bool:
        """Enter cbreak mode and start reading; False (nothing done) when ``fd`` is not a tty."""
        try:
            is_tty = os.isatty(self.fd)
        except OSError:
            is_tty = False
        if not is_tty:
            self.skipped = "input is not a terminal: no console keys (use the window keys, keypad or a script)"
            return False
        import termios
        import tty
        self._saved = termios.tcgetattr(self.fd)
        tty.setcbreak(self.fd, termios.TCSANOW)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="console-keys", daemon=True)
        self._thread.start()
        return True

    def stop(self) -> None:
        """Stop the thread and restore the terminal (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(1.0)
            self._thread = None
        if self._saved is not None:
            import termios
            try:
                termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)
            except termios.error:
                pass
            self._saved = None

    def __enter__(self) -> "KeyReader":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self.fd], [], [], self.poll_s)
            except (OSError, ValueError):
                return
            if not ready:
                self._dispatch(self._decoder.flush())
                continue
            try:
                data = os.read(self.fd, 256)
            except OSError:
                return
            if not data:
                return                                  # the terminal went away
            self._dispatch(self._decoder.feed(data.decode("utf-8", errors="replace")))

    def _dispatch(self, keys: list[str]) -> None:
        for key in keys:
            self.keys_read += 1
            binding = self.key_map.get(key)
            if binding is not None:
                self.bus.put_key(key, self.key_map, source="terminal")
            if self.on_key is not None:
                try:
                    self.on_key(key, binding)
                except Exception:   # noqa: BLE001 - a display callback must not stop the keys
                    pass


__all__ = ["LastStrike", "ConsoleStatus", "render_status", "screen_update", "keys_help", "StatusBoard",
           "RateMeter", "KeyDecoder", "KeyReader", "PANEL_WIDTH"]
