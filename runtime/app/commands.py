"""The command bus: every supervisor input (terminal keys, window keys, HID keypad, command script)
as one stream of :class:`BusCommand` for the frame loop.

- **Vocabulary** (:data:`COMMANDS`): the keypad's (:class:`vrfighter.drivers.keypad.Command`: the four
  strikes, next/previous/numbered character, follow/fixed, pause, mark) plus ``character NAME``
  (switch by name), ``reset_position`` and ``quit``. Text form: ``left_punch``,
  ``select_character 2``, ``character child``, ``mark free text``.
- **Script** (:func:`parse_script`, :func:`load_script`): lines ``TIME COMMAND [ARGUMENT]``, time
  in seconds since the session start, non-decreasing; ``#`` starts a comment; blank lines are
  ignored. Every problem of a file is reported at once by :class:`ScriptError`, each naming the
  file and line. :class:`ScriptScheduler` releases a script's commands when their time comes.
- **Keys**: :func:`terminal_key_map` turns the rig file's ``[supervisor.keys]`` (HID key names,
  as ``vrfighter.drivers.keypad``) into the byte sequences a terminal sends; the console's built-in keys
  (``q`` / Ctrl-C quit, ``r`` reset position) fill only keys the rig leaves free, except Ctrl-C,
  which always quits.
- **Bus** (:class:`CommandBus`): thread-safe; ``put`` from any thread (console reader, keypad
  callback, window), ``drain(t)`` once per frame on the frame loop: the script commands due by
  ``t`` and everything queued, in time order. Never blocks.
"""

from __future__ import annotations

import itertools
import math
import os
import queue
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Mapping, Sequence

from vrfighter.drivers.keypad import Command, KeyMapError, SupervisorCommand, parse_key
from vrfighter.motion.strikes import KINDS as STRIKES

CHARACTER_COMMANDS = ("next_character", "previous_character", "select_character", "character")
COMMANDS = tuple(dict.fromkeys([c.value for c in Command] + ["character", "reset_position", "quit"]))
"""Every command the bus carries."""
SOURCES = ("script", "terminal", "window", "keypad", "api")
DEMO_SCRIPT = Path(__file__).with_name("scripts") / "demo.txt"
"""The shipped demo command script (eight strikes and character switches over 20 s)."""


class CommandError(ValueError):
    """A command text that is not a command; the message names where it came from."""


@dataclass(frozen=True)
class BusCommand:
    """One supervisor command. ``name``: one of :data:`COMMANDS`; ``argument``: the character
    number (``select_character``), name (``character``) or text (``mark``), else None;
    ``source``: one of :data:`SOURCES`; ``t``: when it was given (script: its scheduled time;
    keys: the bus clock at arrival), seconds since the session start; ``where``: what produced it
    (``"session.txt:3"``, ``"key D"``, ``"keypad KP_6"``)."""

    name: str
    argument: int | str | None = None
    source: str = "api"
    t: float = 0.0
    where: str = ""
    seq: int = field(default=0, compare=False)

    @property
    def is_strike(self) -> bool:
        return self.name in STRIKES

    @property
    def text(self) -> str:
        return self.name if self.argument is None else f"{self.name} {self.argument}"

    def as_log(self) -> dict:
        """Fields for the session log's ``command`` event."""
        return {"command": self.name, "argument": self.argument, "source": self.source,
                "where": self.where, "issued_t": round(self.t, 6)}


def parse_command(text: str, where: str = "command") -> tuple[str, int | str | None]:
    """``"select_character 2"`` -> ``("select_character", 2)``; CommandError naming ``where``."""
    parts = str(text).strip().split(None, 1)
    if not parts:
        raise CommandError(f"{where}: empty command (one of {', '.join(COMMANDS)})")
    name = parts[0].lower()
    rest = parts[1].strip() if len(parts) > 1 else ""
    if name not in COMMANDS:
        import difflib
        close = difflib.get_close_matches(name, COMMANDS, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise CommandError(f"{where}: unknown command {parts[0]!r}{hint}; one of {', '.join(COMMANDS)}")
    if name == "select_character":
        if not rest.isdigit() or int(rest) < 1:
            raise CommandError(f"{where}: select_character needs a character number >= 1, e.g. "
                               f"\"select_character 2\", got {text.strip()!r}")
        return name, int(rest)
    if name == "character":
        if not rest or len(rest.split()) != 1:
            raise CommandError(f"{where}: character needs one character name, e.g. \"character child\", "
                               f"got {text.strip()!r}")
        return name, rest
    if name == "mark":
        return name, rest or None
    if rest:
        raise CommandError(f"{where}: {name} takes no argument, got {text.strip()!r}")
    return name, None


def from_supervisor(cmd: SupervisorCommand, source: str = "keypad", t: float | None = None) -> BusCommand:
    """A keypad :class:`~vrfighter.drivers.keypad.SupervisorCommand` on the bus (``t``: session time; default
    the keypad's own clock reading)."""
    from vrfighter.drivers.keypad import USAGE_NAMES
    key = USAGE_NAMES.get(cmd.usage, f"0x{cmd.usage:02x}")
    return BusCommand(cmd.command.value, cmd.argument, source, cmd.time_s if t is None else t,
                      f"{source} {key}")


# ---------------------------------------------------------------------------------------------
# the script

class ScriptError(ValueError):
    """Problems of a command script: ``problems`` is a list of ``(line, message)``; the message
    lists them all as ``file:line: message``."""

    def __init__(self, problems: Sequence[tuple[int | None, str]], file: str | None = None):
        self.problems = list(problems)
        self.file = file
        name = file or "<script>"
        lines = [f"{name}:{line}: {msg}" if line is not None else f"{name}: {msg}" for line, msg in self.problems]
        super().__init__("\n".join(lines))


@dataclass(frozen=True)
class ScriptLine:
    t: float
    name: str
    argument: int | str | None
    line: int


@dataclass(frozen=True)
class Script:
    """A parsed command script: its lines in time order and the file it came from."""

    lines: tuple[ScriptLine, ...]
    file: str = "<script>"

    @property
    def duration_s(self) -> float:
        return self.lines[-1].t if self.lines else 0.0

    def commands(self) -> list[BusCommand]:
        return [BusCommand(s.name, s.argument, "script", s.t, f"{self.file}:{s.line}") for s in self.lines]


def parse_script(text: str, file: str = "<script>", characters: Sequence[str] | None = None) -> Script:
    """Parse a command script (module docstring). ``characters``: the library's names in order;
    when given, ``character NAME`` and ``select_character N`` are checked against it.
    Raises :class:`ScriptError` with every problem."""
    problems: list[tuple[int, str]] = []
    lines: list[ScriptLine] = []
    last_t = -math.inf
    for number, raw in enumerate(text.splitlines(), start=1):
        body = raw.split("#", 1)[0].strip()
        if not body:
            continue
        parts = body.split(None, 1)
        try:
            t = float(parts[0])
        except ValueError:
            problems.append((number, f"expected TIME COMMAND (e.g. \"5.0 right_punch\"); "
                                     f"{parts[0]!r} is not a time in seconds"))
            continue
        if not math.isfinite(t) or t < 0:
            problems.append((number, f"time must be a finite number of seconds >= 0, got {parts[0]!r}"))
            continue
        if t < last_t:
            problems.append((number, f"time {t:g} s is before the previous line's {last_t:g} s "
                                     "(lines must be in time order)"))
            continue
        if len(parts) < 2:
            problems.append((number, f"no command after the time {parts[0]!r}"))
            continue
        try:
            name, argument = parse_command(parts[1], "command")
        except CommandError as err:
            problems.append((number, str(err).removeprefix("command: ")))
            continue
        if characters is not None:
            if name == "character" and argument not in characters:
                import difflib
                close = difflib.get_close_matches(str(argument), list(characters), n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                problems.append((number, f"unknown character {argument!r}{hint}; known: {', '.join(characters)}"))
                continue
            if name == "select_character" and int(argument) > len(characters):
                problems.append((number, f"select_character {argument}: the library has {len(characters)} "
                                         f"characters ({', '.join(characters)})"))
                continue
        last_t = t
        lines.append(ScriptLine(t, name, argument, number))
    if problems:
        raise ScriptError(problems, file)
    return Script(tuple(lines), file)


def load_script(path: str | os.PathLike, characters: Sequence[str] | None = None) -> Script:
    """Read and parse a command script file; ScriptError names the file (and line)."""
    file = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise ScriptError([(None, f"not UTF-8 text: {err}")], file) from None
    except OSError as err:
        raise ScriptError([(None, f"cannot read: {err.strerror or err}")], file) from None
    return parse_script(text, file, characters)


class ScriptScheduler:
    """Releases a script's commands by time: :meth:`due` returns each command once, when the
    session time reaches it (a late frame gets all that came due, in order)."""

    def __init__(self, script: Script, offset_s: float = 0.0):
        self.script = script
        self.offset_s = offset_s
        self._pending = script.commands()
        self._next = 0

    def due(self, t: float) -> list[BusCommand]:
        out = []
        while self._next < len(self._pending) and self._pending[self._next].t + self.offset_s <= t:
            out.append(self._pending[self._next])
            self._next += 1
        return out

    @property
    def next_time(self) -> float | None:
        if self._next >= len(self._pending):
            return None
        return self._pending[self._next].t + self.offset_s

    @property
    def done(self) -> bool:
        return self._next >= len(self._pending)

    @property
    def remaining(self) -> int:
        return len(self._pending) - self._next


# ---------------------------------------------------------------------------------------------
# keys

#: What a terminal sends for the named keys (xterm / VT220 sequences; keypad keys in the usual
#: numeric mode send the same as the main keys, so a plain key of the same character wins).
TERMINAL_SEQUENCES: dict[str, tuple[str, ...]] = {
    "SPACE": (" ",), "ENTER": ("\r", "\n"), "ESCAPE": ("\x1b",), "TAB": ("\t",),
    "BACKSPACE": ("\x7f", "\x08"), "MINUS": ("-",), "EQUAL": ("=",),
    "UP": ("\x1b[A", "\x1bOA"), "DOWN": ("\x1b[B", "\x1bOB"), "RIGHT": ("\x1b[C", "\x1bOC"),
    "LEFT": ("\x1b[D", "\x1bOD"), "HOME": ("\x1b[H", "\x1bOH", "\x1b[1~"), "END": ("\x1b[F", "\x1bOF", "\x1b[4~"),
    "INSERT": ("\x1b[2~",), "DELETE": ("\x1b[3~",), "PAGE_UP": ("\x1b[5~",), "PAGE_DOWN": ("\x1b[6~",),
    "F1": ("\x1bOP",), "F2": ("\x1bOQ",), "F3": ("\x1bOR",), "F4": ("\x1bOS",),
    "F5": ("\x1b[15~",), "F6": ("\x1b[17~",), "F7": ("\x1b[18~",), "F8": ("\x1b[19~",),
    "F9": ("\x1b[20~",), "F10": ("\x1b[21~",), "F11": ("\x1b[23~",), "F12": ("\x1b[24~",),
    "KP_SLASH": ("/",), "KP_ASTERISK": ("*",), "KP_MINUS": ("-",), "KP_PLUS": ("+",),
    "KP_ENTER": ("\r", "\n"), "KP_DOT": (".",), "KP_0": ("0",),
    **{f"KP_{d}": (str(d),) for d in range(1, 10)},
    **{str(d): (str(d),) for d in range(10)},
}
for _c in "ABCDEFGHIJKLMNOPQRSTUVWXYZ":
    TERMINAL_SEQUENCES[_c] = (_c.lower(), _c)

#: The console's own keys, used where the rig file does not bind the key.
BUILTIN_TERMINAL_KEYS: dict[str, tuple[str, int | str | None]] = {
    "q": ("quit", None), "Q": ("quit", None), "r": ("reset_position", None), "R": ("reset_position", None),
}
CTRL_C = "\x03"

Binding = tuple[str, "int | str | None"]


def key_bindings(keys: Mapping[str, str], where: str = "[supervisor.keys]") -> dict[str, Binding]:
    """The rig file's key table (key name -> command text) as ``{KEY_NAME: (command, argument)}``
    with names upper-cased and checked against ``vrfighter.drivers.keypad.KEY_NAMES``. Raises
    :class:`~vrfighter.drivers.keypad.KeyMapError` / :class:`CommandError` naming the entry."""
    out: dict[str, Binding] = {}
    for key, text in keys.items():
        entry = f"{where} {key}"
        parse_key(key, entry)   # a name the keypad knows, or a usage
        out[str(key).upper()] = parse_command(text, entry)
    return out


def terminal_key_map(keys: Mapping[str, str] | None = None, builtin: bool = True) -> dict[str, Binding]:
    """Terminal byte sequences -> ``(command, argument)`` from a rig key table (default: the
    rig file's defaults). Keys a terminal cannot send (modifiers, ``0x..`` usages, PRINT_SCREEN)
    are left out; a plain key beats a keypad key sending the same character."""
    if keys is None:
        from vrfighter.rig.rigfile import DEFAULT_SUPERVISOR_KEYS
        keys = DEFAULT_SUPERVISOR_KEYS
    bindings = key_bindings(keys)
    out: dict[str, Binding] = {}
    # keypad names first, so that the plain keys (same characters) overwrite them
    for name in sorted(bindings, key=lambda n: not n.startswith("KP_")):
        for seq in TERMINAL_SEQUENCES.get(name, ()):
            out[seq] = bindings[name]
    if builtin:
        for seq, binding in BUILTIN_TERMINAL_KEYS.items():
            out.setdefault(seq, binding)
    out[CTRL_C] = ("quit", None)
    return out


def terminal_key_map_from_rig(rig) -> dict[str, Binding]:
    """:func:`terminal_key_map` of a loaded :class:`vrfighter.rig.rigfile.Rig`'s ``[supervisor.keys]``."""
    return terminal_key_map(rig.supervisor.keys)


def hid_key_map_from_rig(rig):
    """The rig's ``[supervisor.keys]`` as a ``vrfighter.drivers.keypad`` key map (usage -> binding), for a
    keypad without its own ``[devices.keypad.keys]``."""
    from vrfighter.drivers.keypad import parse_key_map
    return parse_key_map(rig.supervisor.keys, "[supervisor.keys]")


def describe_key(seq: str) -> str:
    """A readable name of a terminal sequence (for ``where`` and the help line)."""
    if seq == CTRL_C:
        return "Ctrl-C"
    if len(seq) == 1 and seq.isalpha():
        return seq.upper()
    for name, seqs in TERMINAL_SEQUENCES.items():
        if seq in seqs and not name.startswith("KP_"):
            return name
    return seq if seq.isprintable() else repr(seq)


# ---------------------------------------------------------------------------------------------
# the bus

class CommandBus:
    """One queue for every input (module docstring). ``clock``: session seconds for commands put
    without a time. ``script``: an optional :class:`ScriptScheduler` released by :meth:`drain`.
    ``sources``: callables polled by :meth:`drain` that return new commands (e.g. a keypad's
    ``poll`` wrapped by :meth:`add_keypad`)."""

    def __init__(self, clock: Callable[[], float] | None = None, script: ScriptScheduler | None = None):
        self.clock = clock or (lambda: 0.0)
        self.script = script
        self._queue: queue.SimpleQueue[BusCommand] = queue.SimpleQueue()
        self._seq = itertools.count(1)
        self._lock = threading.Lock()
        self._sources: list[Callable[[], Iterable[BusCommand]]] = []
        self.history: list[BusCommand] = []
        self.keep_history = True

    def put(self, name_or_command: str | BusCommand, argument: int | str | None = None, *,
            source: str = "api", t: float | None = None, where: str = "") -> BusCommand:
        """Queue a command (a :class:`BusCommand`, or its name and argument). Thread-safe."""
        if isinstance(name_or_command, BusCommand):
            cmd = name_or_command
        else:
            if name_or_command not in COMMANDS:
                raise CommandError(f"{where or source}: unknown command {name_or_command!r}")
            cmd = BusCommand(name_or_command, argument, source, self.clock() if t is None else t, where)
        with self._lock:
            cmd = BusCommand(cmd.name, cmd.argument, cmd.source, cmd.t, cmd.where, next(self._seq))
        self._queue.put(cmd)
        return cmd

    def put_text(self, text: str, *, source: str = "api", t: float | None = None, where: str = "") -> BusCommand:
        """Queue a command given as text (``"character child"``); CommandError if it is not one."""
        name, argument = parse_command(text, where or source)
        return self.put(name, argument, source=source, t=t, where=where)

    def put_key(self, seq: str, key_map: Mapping[str, Binding], *, source: str = "terminal",
                t: float | None = None) -> BusCommand | None:
        """Queue the command bound to a key sequence; ``None`` (nothing queued) for a free key."""
        binding = key_map.get(seq)
        if binding is None:
            return None
        return self.put(binding[0], binding[1], source=source, t=t, where=f"key {describe_key(seq)}")

    def add_source(self, poll: Callable[[], Iterable[BusCommand]]) -> None:
        self._sources.append(poll)

    def add_keypad(self, keypad, source: str = "keypad") -> None:
        """Poll a :class:`vrfighter.drivers.keypad.Keypad` at every drain (its commands get the bus time)."""
        self.add_source(lambda: [from_supervisor(c, source, self.clock()) for c in keypad.poll()])

    def drain(self, t: float | None = None) -> list[BusCommand]:
        """Everything for this frame: script commands due by ``t`` (default the clock), polled
        sources and queued commands, ordered by time then arrival. Never blocks; a failing
        source is skipped (its error is not the frame loop's)."""
        now = self.clock() if t is None else t
        out: list[BusCommand] = []
        if self.script is not None:
            out += [BusCommand(c.name, c.argument, c.source, c.t, c.where, next(self._seq))
                    for c in self.script.due(now)]
        for poll in self._sources:
            try:
                for c in poll():
                    out.append(BusCommand(c.name, c.argument, c.source, c.t, c.where, next(self._seq)))
            except Exception:   # noqa: BLE001 - a broken device must not stop the frame
                import logging
                logging.getLogger("vrfighter.commands").exception("command source failed")
        while True:
            try:
                out.append(self._queue.get_nowait())
            except queue.Empty:
                break
        out.sort(key=lambda c: (c.t, c.seq))
        if self.keep_history:
            self.history += out
        return out


__all__ = ["STRIKES", "COMMANDS", "SOURCES", "CommandError", "BusCommand", "parse_command", "from_supervisor",
           "ScriptError", "ScriptLine", "Script", "parse_script", "load_script", "ScriptScheduler",
           "TERMINAL_SEQUENCES", "BUILTIN_TERMINAL_KEYS", "key_bindings", "terminal_key_map",
           "terminal_key_map_from_rig", "hid_key_map_from_rig", "describe_key", "CommandBus", "KeyMapError"]
