"""Command bus: command texts, the script format and its errors, the scheduler, key maps, the bus."""

from __future__ import annotations

import threading

import pytest

from vrfighter.drivers.keypad import Command, KeyMapError, SupervisorCommand
from vrfighter.rig.rigfile import load_rig
from vrfighter.runtime.app.commands import (BusCommand, CommandBus, CommandError, ScriptError, ScriptScheduler,
                              describe_key, from_supervisor, hid_key_map_from_rig, load_script,
                              parse_command, parse_script, terminal_key_map,
                              terminal_key_map_from_rig)

CHARACTERS = ["child", "woman", "man", "tall", "long-arms", "short-legs"]

SCRIPT = """\
# an experiment: two strikes, a character switch
5.0 right_punch
8.0 character child      # switch by name
8.0 left_kick
12.5 select_character 3

20 mark end of block A
"""


def test_parse_command_forms():
    assert parse_command("left_punch") == ("left_punch", None)
    assert parse_command("  Select_Character 2 ") == ("select_character", 2)
    assert parse_command("character long-arms") == ("character", "long-arms")
    assert parse_command("mark block 2 start") == ("mark", "block 2 start")
    assert parse_command("mark") == ("mark", None)
    assert parse_command("quit") == ("quit", None) and parse_command("reset_position")[0] == "reset_position"
    for bad, match in (("", "empty"), ("left_punsh", "did you mean 'left_punch'"),
                       ("select_character 0", ">= 1"), ("select_character x", ">= 1"),
                       ("character", "one character name"), ("character a b", "one character name"),
                       ("right_kick now", "takes no argument")):
        with pytest.raises(CommandError, match=match):
            parse_command(bad, "here")


def test_parse_script():
    script = parse_script(SCRIPT, "exp.txt", CHARACTERS)
    assert [(s.t, s.name, s.argument, s.line) for s in script.lines] == [
        (5.0, "right_punch", None, 2), (8.0, "character", "child", 3), (8.0, "left_kick", None, 4),
        (12.5, "select_character", 3, 5), (20.0, "mark", "end of block A", 7)]
    cmds = script.commands()
    assert cmds[1] == BusCommand("character", "child", "script", 8.0, "exp.txt:3")
    assert script.duration_s == 20.0


def test_script_errors_name_file_and_every_line():
    text = "1.0 right_punch\nabc left_punch\n-1 left_kick\n3.0\n3.0 mark\n2.0 right_kick\n4 character elf\n" \
           "5 select_character 9\n6 jump\n7 left_kick extra\nnan right_punch\ninf right_punch\n"
    with pytest.raises(ScriptError) as info:
        parse_script(text, "s.txt", CHARACTERS)
    err = info.value
    lines = [line for line, _ in err.problems]
    assert lines == [2, 3, 4, 6, 7, 8, 9, 10, 11, 12]
    msg = str(err)
    for fragment in ("s.txt:2: expected TIME COMMAND", "s.txt:3: time must be", "s.txt:4: no command",
                     "s.txt:6: time 2 s is before the previous line's 3 s", "s.txt:7: unknown character 'elf'",
                     "s.txt:8: select_character 9", "s.txt:9: unknown command 'jump'",
                     "s.txt:10: left_kick takes no argument", "s.txt:11: time must be", "s.txt:12: time must be"):
        assert fragment in msg
    # without a library, names are not checked
    assert parse_script("4 character elf", "s.txt").lines[0].argument == "elf"


def test_load_script(tmp_path):
    p = tmp_path / "exp.txt"
    p.write_text(SCRIPT)
    assert len(load_script(p, CHARACTERS).lines) == 5
    with pytest.raises(ScriptError, match="missing.txt: cannot read"):
        load_script(tmp_path / "missing.txt")
    b = tmp_path / "bin.txt"
    b.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ScriptError, match="not UTF-8"):
        load_script(b)


def test_scheduler_releases_by_time_once():
    sched = ScriptScheduler(parse_script(SCRIPT, "exp.txt"))
    assert sched.due(4.99) == [] and sched.next_time == 5.0
    assert [c.name for c in sched.due(5.0)] == ["right_punch"]
    assert sched.due(5.5) == []
    assert [c.name for c in sched.due(13.0)] == ["character", "left_kick", "select_character"]
    assert sched.remaining == 1 and not sched.done
    assert [c.name for c in sched.due(100)] == ["mark"]
    assert sched.done and sched.next_time is None and sched.due(200) == []
    late = ScriptScheduler(parse_script(SCRIPT), offset_s=1.0)
    assert late.due(5.5) == [] and len(late.due(6.0)) == 1


def test_terminal_key_map_from_rig_file():
    rig = load_rig("laptop")
    keys = terminal_key_map_from_rig(rig)
    assert keys["a"] == keys["A"] == ("left_punch", None)
    assert keys["d"] == ("right_punch", None) and keys["z"] == ("left_kick", None) and keys["c"] == ("right_kick", None)
    assert keys["\x1b[6~"] == ("next_character", None) and keys["\x1b[5~"] == ("previous_character", None)
    assert keys[" "] == ("toggle_pause", None) and keys["f"] == ("toggle_follow", None)
    assert keys["3"] == ("select_character", 3)
    assert keys["q"] == ("quit", None) and keys["\x03"] == ("quit", None) and keys["r"] == ("reset_position", None)
    # the HID map of the same table
    hid = hid_key_map_from_rig(rig)
    assert hid[0x07] == (Command.RIGHT_PUNCH, None)      # D


def test_terminal_key_map_precedence_and_errors():
    keys = terminal_key_map({"KP_4": "left_punch", "4": "select_character 4", "Q": "mark",
                             "KP_PLUS": "next_character", "LEFT_SHIFT": "mark"}, builtin=True)
    assert keys["4"] == ("select_character", 4)          # the plain key wins over the keypad key
    assert keys["+"] == ("next_character", None)
    assert keys["q"] == ("mark", None)                   # the rig overrides a built-in key ...
    assert keys["\x03"] == ("quit", None)                # ... but never Ctrl-C
    assert keys["r"] == ("reset_position", None)
    with pytest.raises(KeyMapError, match="NOPE"):
        terminal_key_map({"NOPE": "left_punch"})
    with pytest.raises(CommandError, match=r"\[supervisor.keys\] A"):
        terminal_key_map({"A": "punch"})
    assert describe_key("a") == "A" and describe_key("\x1b[6~") == "PAGE_DOWN" and describe_key(" ") == "SPACE"
    assert describe_key("\x03") == "Ctrl-C"


class FakeKeypad:
    def __init__(self):
        self.pending = [SupervisorCommand(Command.RIGHT_KICK, None, 0x5B, 123.0),
                        SupervisorCommand(Command.SELECT_CHARACTER, 2, 0x1F, 123.1)]

    def poll(self):
        out, self.pending = self.pending, []
        return out


def test_bus_orders_every_source_by_time():
    now = [0.0]
    script = ScriptScheduler(parse_script("1.0 right_punch\n2.0 character child\n", "exp.txt"))
    bus = CommandBus(clock=lambda: now[0], script=script)
    keypad = FakeKeypad()
    bus.add_keypad(keypad)
    keys = terminal_key_map()
    now[0] = 0.5
    assert bus.put_key("a", keys).where == "key A"
    assert bus.put_key("x", keys) is None                 # a free key queues nothing
    bus.put_text("mark hello", source="window", t=0.2)
    now[0] = 1.2
    out = bus.drain()
    assert [(c.name, c.source) for c in out] == [("mark", "window"), ("left_punch", "terminal"),
                                                 ("right_punch", "script"), ("right_kick", "keypad"),
                                                 ("select_character", "keypad")]
    assert out[3].t == 1.2 and out[3].where == "keypad KP_3" and out[4].argument == 2
    assert bus.drain(1.5) == []
    assert [c.argument for c in bus.drain(2.0)] == ["child"]
    with pytest.raises(CommandError):
        bus.put("fly")


def test_bus_survives_a_failing_source_and_threads():
    bus = CommandBus()
    bus.add_source(lambda: 1 / 0)
    errors = []

    def producer(k):
        try:
            for i in range(500):
                bus.put("mark", f"{k}-{i}", source="api", t=float(i))
        except Exception as err:   # pragma: no cover
            errors.append(err)
    threads = [threading.Thread(target=producer, args=(k,)) for k in range(4)]
    for th in threads:
        th.start()
    got = []
    while any(th.is_alive() for th in threads):
        got += bus.drain(0.0)
    for th in threads:
        th.join()
    got += bus.drain(0.0)
    assert not errors and len(got) == 2000
    assert len({c.argument for c in got}) == 2000


def test_from_supervisor_and_log_fields():
    c = from_supervisor(SupervisorCommand(Command.LEFT_PUNCH, None, 0x5C, 9.0), t=3.25)
    assert (c.name, c.argument, c.source, c.t, c.where) == ("left_punch", None, "keypad", 3.25, "keypad KP_4")
    assert c.is_strike and c.text == "left_punch"
    assert c.as_log() == {"command": "left_punch", "argument": None, "source": "keypad",
                          "where": "keypad KP_4", "issued_t": 3.25}
