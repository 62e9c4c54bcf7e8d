"""drivers.receiver under a flood (loopback only, bounded: 2 s): 20,000 garbage datagrams/s from
127.0.0.2 (random bytes and forged DTrack frames, fr 999999999) and the real 60 Hz stream from
127.0.0.1, to a receiver that allows only 127.0.0.1. The goal is >= 99 % delivered (the bench
figure); the test asks 90 %, stable on a busy 2-core machine. No forged frame may get through
and the frame-loss statistic stays sane."""

from __future__ import annotations

import socket

import pytest

from vrfighter.bench.bench_dtrack import flood


def _can_send_from(address: str) -> bool:
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind((address, 0))
        return True
    except OSError:
        return False


@pytest.mark.skipif(not _can_send_from("127.0.0.2"), reason="cannot send from 127.0.0.2 here")
def test_flood_from_a_stranger_does_not_starve_the_real_stream():
    result = flood(seconds=2.0, garbage_rate=20000.0)
    assert result.garbage_sent >= 20000  # the flood really happened (>= 10,000/s)
    assert result.forged_delivered == 0
    assert result.real_delivered >= 0.9 * result.real_sent, result
    assert result.rejected >= 0.5 * result.garbage_sent  # most reached the socket and were dropped
    assert result.missing_frames <= result.real_sent - result.real_delivered + 1
