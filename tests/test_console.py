"""Supervisor console: the status panel text, the status board fed with log events, the key
decoder, and the raw-key reader on a real pseudo-terminal."""

from __future__ import annotations

import os
import pty
import termios
import time

import pytest

from vrfighter.rig.rigfile import load_rig
from vrfighter.runtime.app.commands import CommandBus, terminal_key_map_from_rig
from vrfighter.runtime.app.console import (ConsoleStatus, KeyDecoder, KeyReader, LastStrike, RateMeter, StatusBoard,
                             keys_help, render_status, screen_update)


def test_panel_shows_everything():
    s = ConsoleStatus(t=12.34, mode="sim", tracker_status="tracked", tracker_rate_hz=59.9,
                      head_target=(0.012, 1.6, 1.5), fighter_state="strike", character="child",
                      follow=False, distance_m=0.72, frame_ms=4.2, strikes=3, hits=2, misses=1,
                      last_strike=LastStrike(3, "right_foot", 12.0, "135_04:kick#2", "135", 1.37, False,
                                             "hit", 0.0123, 0.02),
                      log_path="vrfighter-logs/s.jsonl")
    text = render_status(s)
    for fragment in ("tracked", "59.9 Hz", "(+0.012, +1.600, +1.500) m", "strike", "child", "fixed",
                     "#3 right_foot", "HIT  error 1.2 cm", "clip 135_04:kick#2", "actor 135", "search 1.37 ms",
                     "3: 2 hits, 1 misses", "t=   12.3 s", "frame 4.2 ms", "distance 0.72 m"):
        assert fragment in text, fragment
    assert all(len(line) <= 78 for line in text.splitlines())
    s.last_strike = LastStrike(4, "left_hand", 13.0, result="miss", error_m=0.02, head_distance_m=0.41)
    s.tracker_status = "lost"
    s.paused = True
    text = render_status(s, width=60)
    assert "MISS error 2.0 cm, head 41.0 cm" in text and "LOST" in text and "PAUSED" in text
    assert all(len(line) <= 60 for line in text.splitlines())
    empty = render_status(ConsoleStatus())
    assert "no strike yet" in empty and "head -" in empty


def test_screen_update_redraws_in_place():
    out = screen_update("a\nb")
    assert out.startswith("\x1b[H") and out.endswith("\x1b[J") and out.count("\x1b[K") == 2


def test_keys_help_from_the_rig():
    text = keys_help(terminal_key_map_from_rig(load_rig("laptop")))
    for fragment in ("A left_punch", "D right_punch", "Z left_kick", "C right_kick", "PAGE_DOWN next_character",
                     "SPACE toggle_pause", "Q quit", "R reset_position", "1-5 character N"):
        assert fragment in text, fragment
    assert all(len(line) <= 78 for line in text.splitlines())


def test_status_board_follows_the_log_events():
    board = StatusBoard(ConsoleStatus(mode="sim"))
    board.frame(t=1.0, tracker_status="tracked", head_target=(0, 1.6, 1.5), fighter_state="guard",
                character="man", frame_ms=3.0, tracker_rate_hz=60.0)
    board.apply("strike_start", {"t": 1.0, "strike": 1, "limb": "left_hand"})
    assert "#1 left_hand" in board.render() and "pending" in board.render()
    board.apply("selection", {"t": 1.01, "strike": 1, "clip": "c1", "actor": "13", "search_ms": 1.5, "fallback": True})
    board.apply("hit", {"t": 1.6, "strike": 1, "limb": "left_hand", "error_m": 0.01, "head_distance_m": 0.02})
    text = board.render()
    assert "HIT  error 1.0 cm" in text and "clip c1" in text and "(fallback)" in text
    board.apply("strike_start", {"t": 2.0, "strike": 2, "limb": "right_foot"})
    board.apply("miss", {"t": 2.1, "strike": 1, "limb": "left_hand", "error_m": 0.5, "head_distance_m": 0.5})
    assert "#2 right_foot" in board.render() and "pending" in board.render()   # a stale result is not shown
    board.apply("command", {"t": 3.0, "command": "right_punch", "accepted": False, "reason": "tracking lost"})
    board.apply("tracking_lost", {"t": 3.1})
    board.apply("character", {"t": 3.2, "character": "child", "previous": "man"})
    text = board.render()
    assert "right_punch refused: tracking lost" in text and "TRACKING LOST" in text and "man -> child" in text
    assert "2: 1 hits, 1 misses" in text


def test_rate_meter():
    m = RateMeter(1.0)
    for k in range(121):
        m.tick(k / 60)
    assert m.rate(2.0) == pytest.approx(60.0, rel=0.02)
    assert m.rate(10.0) == 0.0


def test_key_decoder_sequences_across_reads():
    d = KeyDecoder()
    assert d.feed("ad\x1b[6~q") == ["a", "d", "\x1b[6~", "q"]
    assert d.feed("\x1b[") == [] and d.feed("5") == [] and d.feed("~x") == ["\x1b[5~", "x"]
    assert d.feed("\x1bOP") == ["\x1bOP"]
    assert d.feed("\x1b") == [] and d.flush() == ["\x1b"]
    assert d.feed("\x1bz") == ["\x1b", "z"]
    assert d.flush() == []


def test_reader_skips_without_a_terminal(tmp_path):
    r, w = os.pipe()
    try:
        reader = KeyReader(CommandBus(), fd=r)
        assert reader.start() is False and "not a terminal" in reader.skipped
        reader.stop()
    finally:
        os.close(r)
        os.close(w)


def test_reader_on_a_pseudo_terminal_feeds_the_bus():
    master, slave = pty.openpty()
    try:
        before = termios.tcgetattr(slave)
        bus = CommandBus(clock=lambda: 7.0)
        seen = []
        reader = KeyReader(bus, terminal_key_map_from_rig(load_rig("laptop")), fd=slave,
                           on_key=lambda k, b: seen.append((k, b)))
        assert reader.start() is True
        mode = termios.tcgetattr(slave)
        assert not mode[3] & termios.ICANON and not mode[3] & termios.ECHO   # cbreak: keys at once, no echo
        os.write(master, b"dx\x1b[6~2q")
        deadline = time.monotonic() + 3.0
        got = []
        while len(got) < 4 and time.monotonic() < deadline:
            got += bus.drain(7.0)
            time.sleep(0.01)
        reader.stop()
        assert [(c.name, c.argument) for c in got] == [("right_punch", None), ("next_character", None),
                                                       ("select_character", 2), ("quit", None)]
        assert all(c.source == "terminal" and c.t == 7.0 for c in got)
        assert got[0].where == "key D" and got[1].where == "key PAGE_DOWN"
        assert ("x", None) in seen                       # a free key reaches the callback only
        assert termios.tcgetattr(slave) == before        # terminal restored
    finally:
        os.close(master)
        os.close(slave)
