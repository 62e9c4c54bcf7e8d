"""Supervisor keypad: boot-keyboard reports -> commands, via an injected device with hidapi's
read interface; several keys at once, key repeat, unplug and replug."""

from __future__ import annotations

import logging
import queue
import threading
import time

import pytest
from hypothesis import given, settings, strategies as st

from vrfighter.drivers import keypad as kp
from vrfighter.drivers.keypad import Command, KeyEvent, SupervisorCommand

KP_1, KP_3, KP_4, KP_6 = 0x59, 0x5B, 0x5C, 0x5E
KP_PLUS, KP_MINUS = 0x57, 0x56
A, D = 0x04, 0x07
LEFT_SHIFT = 0xE1


def report(*keys, modifiers=0):
    """An 8-byte boot-protocol keyboard report."""
    keys = list(keys) + [0] * (6 - len(keys))
    return [modifiers, 0] + keys


class FakeHid:
    """hidapi's device interface: ``read(max_length, timeout_ms)`` returns the next scripted report
    (or ``[]`` after the timeout), raises a scripted exception; ``close()``."""

    def __init__(self):
        self.script: queue.Queue = queue.Queue()
        self.closed = False
        self.reads = 0

    def push(self, *items):
        for item in items:
            self.script.put(item)

    def read(self, max_length, timeout_ms=0):
        assert timeout_ms >= 1, "hidapi treats 0 as 'no timeout' for hid_read"
        self.reads += 1
        if self.closed:
            raise ValueError("not open")
        try:
            item = self.script.get(timeout=timeout_ms / 1000)
        except queue.Empty:
            return []
        if isinstance(item, BaseException):
            raise item
        return list(item)[:max_length]

    def close(self):
        self.closed = True


class Plug:
    """An opener: raises ``OSError('open failed')`` while unplugged, else returns a new FakeHid."""

    def __init__(self, plugged=True):
        self.plugged = threading.Event()
        if plugged:
            self.plugged.set()
        self.devices: list[FakeHid] = []
        self.attempts = 0
        self.opened = threading.Event()

    def __call__(self):
        self.attempts += 1
        if not self.plugged.is_set():
            raise OSError("open failed")
        device = FakeHid()
        self.devices.append(device)
        self.opened.set()
        return device

    @property
    def device(self) -> FakeHid:
        return self.devices[-1]


def wait_for(predicate, timeout=2.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.005)
    return False


def collect(keypad, n, timeout=2.0):
    got = []
    wait_for(lambda: (got.extend(keypad.poll()), len(got) >= n)[1], timeout)
    return got


def kinds(commands):
    return [(c.command, c.argument, c.repeat) for c in commands]


# ---- the pure decoder -------------------------------------------------------------------------

def downs_ups(events):
    return [("down" if e.down else "up", e.usage, e.repeat) for e in events]


def test_single_key_down_and_up():
    decoder = kp.BootKeyboardDecoder()
    assert downs_ups(decoder.feed(report(KP_4), 1.0)) == [("down", KP_4, False)]
    assert downs_ups(decoder.feed(report(), 1.1)) == [("up", KP_4, False)]
    assert decoder.held == ()


def test_several_keys_at_once():
    decoder = kp.BootKeyboardDecoder()
    assert downs_ups(decoder.feed(report(KP_4, KP_6), 0.0)) == [("down", KP_4, False), ("down", KP_6, False)]
    assert downs_ups(decoder.feed(report(KP_6), 0.1)) == [("up", KP_4, False)]
    # the keyboard may list held keys in any slot order; only changes count
    assert downs_ups(decoder.feed(report(KP_1, KP_6), 0.2)) == [("down", KP_1, False)]
    assert downs_ups(decoder.feed(report(KP_6, KP_1), 0.3)) == []
    assert downs_ups(decoder.feed(report(KP_3), 0.4)) == [
        ("up", KP_6, False), ("up", KP_1, False), ("down", KP_3, False)]


def test_modifiers_are_keys():
    decoder = kp.BootKeyboardDecoder()
    assert downs_ups(decoder.feed(report(A, modifiers=0x02), 0.0)) == [
        ("down", LEFT_SHIFT, False), ("down", A, False)]
    assert downs_ups(decoder.feed(report(A), 0.1)) == [("up", LEFT_SHIFT, False)]


def test_identical_reports_are_not_new_presses():
    decoder = kp.BootKeyboardDecoder(repeat_delay_s=None)
    assert len(decoder.feed(report(KP_4), 0.0)) == 1
    for t in (0.03, 0.06, 0.09):
        assert decoder.feed(report(KP_4), t) == []


def test_rollover_error_and_short_reports_keep_state():
    decoder = kp.BootKeyboardDecoder()
    decoder.feed(report(KP_4), 0.0)
    assert decoder.feed([0, 0, 1, 1, 1, 1, 1, 1], 0.1) == []
    assert decoder.feed([0, 0], 0.2) == []
    assert decoder.held == (KP_4,) and decoder.ignored_reports == 2
    assert downs_ups(decoder.feed(report(), 0.3)) == [("up", KP_4, False)]


def test_report_id_is_stripped_and_others_ignored():
    decoder = kp.BootKeyboardDecoder(report_id=1)
    assert downs_ups(decoder.feed([1] + report(KP_6), 0.0)) == [("down", KP_6, False)]
    assert decoder.feed([3, 0x01, 0x00], 0.1) == []     # e.g. a consumer-control report
    assert decoder.held == (KP_6,)


def test_typematic_repeat_of_the_last_key():
    decoder = kp.BootKeyboardDecoder(repeat_delay_s=0.5, repeat_interval_s=0.25)
    decoder.feed(report(A), 0.0)
    assert decoder.next_repeat_s() == 0.5
    assert decoder.due(0.49) == []
    assert decoder.due(0.5) == [KeyEvent(A, True, True, 0.5)]
    assert decoder.due(0.6) == []
    assert decoder.due(0.75) == [KeyEvent(A, True, True, 0.75)]
    assert len(decoder.due(5.0)) == 1                    # a late reader gets one, not a burst
    assert decoder.due(5.1) == []
    decoder.feed(report(A, D), 6.0)                      # the newest key takes over the repeat
    assert decoder.due(6.5) == [KeyEvent(D, True, True, 6.5)]
    decoder.feed(report(A), 6.6)                         # releasing it stops the repeat
    assert decoder.next_repeat_s() is None and decoder.due(9.0) == []


def test_release_all():
    decoder = kp.BootKeyboardDecoder()
    decoder.feed(report(KP_4, KP_6), 0.0)
    assert downs_ups(decoder.release_all(1.0)) == [("up", KP_4, False), ("up", KP_6, False)]
    assert downs_ups(decoder.feed(report(KP_4), 2.0)) == [("down", KP_4, False)]


def test_commands_for_default_map_and_repeat_policy():
    events = [KeyEvent(KP_4, True, False, 0.0), KeyEvent(KP_4, True, True, 0.5),
              KeyEvent(KP_PLUS, True, False, 1.0), KeyEvent(KP_PLUS, True, True, 1.5),
              KeyEvent(KP_PLUS, False, False, 1.6), KeyEvent(0x1F, True, False, 2.0),
              KeyEvent(0x45, True, False, 2.1)]                 # "2" selects character 2; F12 unbound
    assert kinds(kp.commands_for(events)) == [
        (Command.LEFT_PUNCH, None, False), (Command.NEXT_CHARACTER, None, False),
        (Command.NEXT_CHARACTER, None, True), (Command.SELECT_CHARACTER, 2, False)]


def test_default_map_covers_every_command():
    assert {c for c, _ in kp.DEFAULT_KEY_MAP.values()} == set(Command)
    assert kp.DEFAULT_KEY_MAP[KP_4] == (Command.LEFT_PUNCH, None)
    assert kp.DEFAULT_KEY_MAP[KP_6] == (Command.RIGHT_PUNCH, None)
    assert kp.DEFAULT_KEY_MAP[KP_1] == (Command.LEFT_KICK, None)
    assert kp.DEFAULT_KEY_MAP[KP_3] == (Command.RIGHT_KICK, None)


def test_parse_key_map():
    table = {"kp_4": "left_punch", "0x5e": "right_punch", "1": "select_character 3", "F1": "mark"}
    assert kp.parse_key_map(table) == {
        KP_4: (Command.LEFT_PUNCH, None), KP_6: (Command.RIGHT_PUNCH, None),
        0x1E: (Command.SELECT_CHARACTER, 3), 0x3A: (Command.MARK, None)}


@pytest.mark.parametrize("table, message", [
    ({"KP_44": "left_punch"}, r"\[devices.keypad.keys\] KP_44: unknown key 'KP_44'"),
    ({"0x02": "left_punch"}, "usage '0x02' is not a key"),
    ({"KP_4": "uppercut"}, "unknown command 'uppercut'"),
    ({"KP_4": "select_character"}, "select_character needs a character number"),
    ({"KP_4": "select_character 0"}, "select_character needs a character number"),
    ({"KP_4": "left_punch now"}, "left_punch takes no argument"),
    ({"KP_4": "left_punch", "0x5C": "mark"}, "0x5C: same key as 'KP_4'"),
])
def test_parse_key_map_errors_name_the_entry(table, message):
    with pytest.raises(kp.KeyMapError, match=message):
        kp.parse_key_map(table)


# ---- the reader thread over an injected device ------------------------------------------------

def test_reports_become_commands_in_order():
    plug = Plug()
    with kp.Keypad(plug, read_timeout_s=0.02) as keypad:
        assert keypad.wait_connected(1.0)
        plug.device.push(report(KP_4, KP_6), report(KP_6), report(), report(0x20), report())
        got = collect(keypad, 3)
    assert kinds(got) == [(Command.LEFT_PUNCH, None, False), (Command.RIGHT_PUNCH, None, False),
                          (Command.SELECT_CHARACTER, 3, False)]
    assert [c.usage for c in got] == [KP_4, KP_6, 0x20]
    assert plug.device.closed


def test_key_repeat_through_the_reader():
    plug = Plug()
    keypad = kp.Keypad(plug, read_timeout_s=0.02, repeat_delay_s=0.05, repeat_interval_s=0.03).start()
    try:
        keypad.wait_connected(1.0)
        plug.device.push(report(KP_PLUS))
        got = collect(keypad, 4)
        plug.device.push(report())
        time.sleep(0.1)
        tail = keypad.poll()
        assert kinds(got[:4]) == [(Command.NEXT_CHARACTER, None, False)] + [(Command.NEXT_CHARACTER, None, True)] * 3
        times = [c.time_s for c in got[:4]]
        # the first repeat waits the delay; later ones keep the cadence (a late one is not made up)
        assert times[1] - times[0] >= 0.05 - 1e-3 and times == sorted(times)
        assert times[3] - times[1] >= 2 * 0.03 - 0.03
        plug.device.push(report(KP_4))       # a held strike key fires once
        time.sleep(0.25)
        plug.device.push(report(), report(KP_4), report())   # pressed again: a second strike
        got = collect(keypad, 2)
        time.sleep(0.05)
        got += keypad.poll()
        assert kinds(got) == [(Command.LEFT_PUNCH, None, False)] * 2
        assert all(c.command is Command.NEXT_CHARACTER for c in tail)
    finally:
        keypad.stop()


def test_unplug_mid_session_recovers_with_one_log_line_each(caplog):
    plug = Plug()
    caplog.set_level(logging.WARNING, logger="vrfighter.keypad")
    keypad = kp.Keypad(plug, name="test pad", read_timeout_s=0.02, retry_s=0.02).start()
    try:
        keypad.wait_connected(1.0)
        first = plug.device
        first.push(report(KP_4))
        assert kinds(collect(keypad, 1)) == [(Command.LEFT_PUNCH, None, False)]
        plug.plugged.clear()
        first.push(OSError("read error"))
        assert wait_for(lambda: plug.attempts >= 5)       # several failed reopen attempts
        assert not keypad.connected
        plug.opened.clear()
        plug.plugged.set()
        assert plug.opened.wait(1.0) and keypad.wait_connected(1.0)
        second = plug.device
        assert second is not first and first.closed
        second.push(report(KP_4), report(), report(KP_1))     # KP_4 held through the unplug: new press
        assert kinds(collect(keypad, 2)) == [(Command.LEFT_PUNCH, None, False), (Command.LEFT_KICK, None, False)]
    finally:
        keypad.stop()
    lines = [r.getMessage() for r in caplog.records if r.name == "vrfighter.keypad"]
    assert lines == ["keypad: lost test pad (read error); retrying every 0.02 s",
                     "keypad: test pad connected again"]
    assert keypad.losses == 1 and keypad.connects == 2


def test_absent_at_start_then_plugged_in(caplog):
    plug = Plug(plugged=False)
    caplog.set_level(logging.WARNING, logger="vrfighter.keypad")
    keypad = kp.Keypad(plug, name="pad", retry_s=0.02, read_timeout_s=0.02).start()
    try:
        assert not keypad.wait_connected(0.1)
        assert keypad.last_error == "open failed"
        plug.plugged.set()
        assert keypad.wait_connected(1.0)
        plug.device.push(report(D))
        assert kinds(collect(keypad, 1)) == [(Command.RIGHT_PUNCH, None, False)]
    finally:
        keypad.stop()
    lines = [r.getMessage() for r in caplog.records if r.name == "vrfighter.keypad"]
    assert lines == ["keypad: pad not available (open failed); retrying every 0.02 s",
                     "keypad: pad connected again"]


def test_failing_callback_does_not_stop_the_reader():
    plug = Plug()
    seen = []

    def callback(command):
        seen.append(command)
        raise RuntimeError("boom")

    with kp.Keypad(plug, on_command=callback, read_timeout_s=0.02) as keypad:
        keypad.wait_connected(1.0)
        plug.device.push(report(KP_4), report(), report(KP_6))
        got = collect(keypad, 2)
    assert [c.command for c in got] == [Command.LEFT_PUNCH, Command.RIGHT_PUNCH]
    assert [c.command for c in seen] == [Command.LEFT_PUNCH, Command.RIGHT_PUNCH]


def test_custom_key_map_and_report_id_from_config():
    plug = Plug()
    keypad = kp.keypad_from_config({"vendor_id": 0x1234, "product_id": 0x5678, "report_id": 1,
                                    "keys": {"KP_7": "toggle_pause"}},
                                   open_device=plug, read_timeout_s=0.02)
    with keypad:
        keypad.wait_connected(1.0)
        plug.device.push([2, 0, 0, 0x5F], [1, 0, 0, KP_4], [1, 0, 0, 0x5F])
        got = collect(keypad, 1)
        time.sleep(0.05)
        got += keypad.poll()
    assert kinds(got) == [(Command.TOGGLE_PAUSE, None, False)]   # KP_4 is unbound in this map


def test_real_hidapi_opener_keeps_retrying_without_a_device():
    opener = kp.hid_opener(vendor_id=0x1234, product_id=0x5678)
    with pytest.raises(OSError):
        opener()
    keypad = kp.Keypad(opener, retry_s=0.02).start()
    try:
        assert not keypad.wait_connected(0.1)
        assert keypad.last_error
    finally:
        keypad.stop()


def test_hid_opener_needs_path_or_ids():
    with pytest.raises(ValueError, match="path, or vendor_id and product_id"):
        kp.hid_opener(vendor_id=0x1234)
    with pytest.raises(ValueError, match="libusb"):
        kp.hid_opener(path="x", backend="usbfs")


def test_probe_against_an_enumeration():
    devices = [{"path": "1-2:1.0", "vendor_id": 0x05AC, "product_id": 0x0250, "serial": "",
                "manufacturer": "Apple", "product": "Keypad", "usage_page": 1, "usage": 6,
                "interface": 0, "keyboard": True}]
    ok, reason = kp.probe({"vendor_id": 0x05AC, "product_id": 0x0250}, lambda: devices)
    assert ok and reason == "HID device 05ac:0250: Apple Keypad at 1-2:1.0"
    assert kp.probe({"path": "1-2:1.0"}, lambda: devices)[0]
    ok, reason = kp.probe({"path": "/dev/hidraw7"}, lambda: devices)
    assert not ok and "no HID path /dev/hidraw7 plugged in" in reason
    assert kp.probe(None)[0] is False
    ok, reason = kp.probe({"vendor_id": 1, "product_id": 2, "keys": {"X": "dance"}}, lambda: devices)
    assert not ok and "unknown command 'dance'" in reason


def test_udev_rules():
    assert kp.udev_rule(0x05AC, 0x0250) == \
        'SUBSYSTEM=="usb", ATTR{idVendor}=="05ac", ATTR{idProduct}=="0250", MODE="0666"'
    assert kp.udev_rule(0x05AC, 0x0250, "hidraw").startswith('KERNEL=="hidraw*", ATTRS{idVendor}=="05ac"')


def test_supervisor_command_is_plain_data():
    command = SupervisorCommand(Command.MARK, None, 0x10, 1.5)
    assert command.repeat is False and Command("mark") is Command.MARK



@settings(max_examples=300, deadline=None)
@given(st.lists(st.lists(st.integers(0, 255), max_size=12), max_size=20))
def test_decoder_fuzz_downs_and_ups_balance(reports):
    decoder = kp.BootKeyboardDecoder(repeat_delay_s=0.1, repeat_interval_s=0.05)
    held = set()
    for i, data in enumerate(reports):
        for event in decoder.feed(data, i * 0.03) + decoder.due(i * 0.03):
            if event.repeat:
                assert event.usage in held
            elif event.down:
                assert event.usage not in held
                held.add(event.usage)
            else:
                assert event.usage in held
                held.remove(event.usage)
        assert held == set(decoder.held)
    assert {e.usage for e in decoder.release_all(99.0)} == held and decoder.held == ()
