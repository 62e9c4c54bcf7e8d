"""drivers.receiver: the pure stream monitor, and the UDP shell over real loopback sockets
(unicast, multicast where the kernel allows, newest-only, size and source filters, lost and
reacquired, clean stop, firewall datagram)."""

from __future__ import annotations

import random
import socket
import threading
import time

import pytest

from vrfighter.drivers.dtrack import Body, Frame, Marker, encode
from vrfighter.drivers.receiver import (FIREWALL_PAYLOAD, Receiver, ReceiverEvent, StreamMonitor, open_socket,
                              peek_fr)

ROT = (0.911812, -0.038421, 0.408806, 0.095040, 0.988324, -0.119094, -0.399457, 0.147444, 0.904817)


def frame(fr: int) -> Frame:
    return Frame(fr=fr, ts=float(f"{3600 + fr / 60:.6f}"), bodies_calibrated=1,
                 bodies=(Body(0, 1.0, (fr + 0.5, -187.216, 1500.0), (1.0, 2.0, 3.0), ROT),),
                 markers=tuple(Marker(i, 1.0, (i * 10.0, 20.0, 30.0 + fr)) for i in range(1, 6)))


@pytest.fixture
def sender():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    yield s
    s.close()


def wait_for(predicate, timeout=2.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.002)
    return predicate()


# ---- the pure monitor --------------------------------------------------------------------

def test_monitor_counts_gaps_out_of_order_and_errors():
    m = StreamMonitor(lost_after=0.5)
    assert m.observe(10, 1.00) == ReceiverEvent("acquired", 1.00, "datagram received")
    assert m.observe(11, 1.01) is None
    m.observe(14, 1.02)                       # 12 and 13 missing
    m.observe(14, 1.03)                       # repeated
    m.observe(2, 1.04, error_lines=3)         # controller restarted; bad lines
    m.observe(None, 1.05, error_lines=1, not_dtrack=True)
    m.observe(3, 1.06, superseded=True)
    s = m.stats
    assert (s.datagrams, s.frames, s.superseded) == (7, 6, 1)
    assert (s.gaps, s.missing_frames, s.out_of_order) == (1, 2, 2)
    assert (s.parse_errors, s.error_lines, s.error_frames) == (2, 4, 1)
    assert s.last_fr == 3 and s.last_arrival == 1.06 and s.tracking


def test_monitor_fr_step_for_divided_output():
    m = StreamMonitor(fr_step=5)
    for fr in (0, 5, 10, 25, 30):
        m.observe(fr, fr / 300)
    assert (m.stats.gaps, m.stats.missing_frames) == (1, 2)


def test_monitor_rate_over_the_window():
    m = StreamMonitor(rate_window=1.0)
    for k in range(121):                      # 60 Hz for 2 s
        m.observe(k, k / 60)
    assert m.stats.rate_hz == pytest.approx(60.0)


def test_monitor_lost_and_reacquired():
    m = StreamMonitor(lost_after=0.5)
    m.observe(1, 10.0)
    assert m.check(10.5) is None               # exactly the limit: not yet
    lost = m.check(10.6)
    assert lost.kind == "lost" and lost.time == 10.6 and "0.600 s" in lost.detail
    assert m.check(11.0) is None               # reported once per silence
    assert not m.stats.tracking and m.stats.lost_events == 1
    back = m.observe(2, 12.0)
    assert back == ReceiverEvent("reacquired", 12.0, "datagram received after 2.000 s of silence")


def test_peek_fr():
    assert peek_fr(b"fr 123\r\nts 1.0\r\n") == 123
    assert peek_fr(b"fr 7") == 7
    assert peek_fr(b"ts 1\r\nfr 2\r\n") is None
    assert peek_fr(b"fr x") is None


# ---- the UDP shell -----------------------------------------------------------------------

def test_unicast_loopback_frames_in_order_and_exact(sender):
    with Receiver(port=0) as rx:
        got = []
        for fr in range(1, 61):
            sender.sendto(encode(frame(fr)), ("127.0.0.1", rx.port))
            r = rx.next(timeout=2.0)
            assert r is not None
            got.append(r)
        assert [r.frame.fr for r in got] == list(range(1, 61))
        assert all(r.frame == frame(r.frame.fr) for r in got)
        assert all(r.source[0] == "127.0.0.1" for r in got)
        assert all(a.arrival < b.arrival for a, b in zip(got, got[1:]))
        s = rx.stats()
        assert (s.frames, s.gaps, s.missing_frames, s.parse_errors) == (60, 0, 0, 0)
        assert rx.events[0].kind == "acquired"


def test_arrival_is_stamped_with_the_monotonic_clock(sender):
    with Receiver(port=0) as rx:
        before = time.monotonic()
        sender.sendto(b"fr 1\r\n", ("127.0.0.1", rx.port))
        r = rx.next(timeout=2.0)
        assert before <= r.arrival <= time.monotonic()


def test_only_the_newest_queued_datagram_is_parsed(sender):
    rx = Receiver(port=0)
    seen = []
    rx.on_datagram = lambda data, arrival, source: seen.append(data)
    try:
        for fr in range(1, 11):                   # queued before the thread runs
            sender.sendto(encode(frame(fr)), ("127.0.0.1", rx.port))
        time.sleep(0.05)
        rx.start()
        r = rx.next(timeout=2.0)
        assert r.frame.fr == 10 and r.seq == 1
        assert rx.next(timeout=0.1) is None       # nothing newer
        s = rx.stats()
        assert (s.frames, s.superseded, s.datagrams, s.missing_frames) == (1, 9, 10, 0)
        assert seen == [encode(frame(fr)) for fr in range(1, 11)]  # recorders still see all
    finally:
        rx.stop()


def test_datagrams_over_32_kib_are_rejected(sender):
    with Receiver(port=0) as rx:
        big = b"fr 1\r\n" + b"6dcov 0 " + b"x" * (32768 - 16) + b"\r\n"
        assert len(big) == 32768
        sender.sendto(big + b"!", ("127.0.0.1", rx.port))
        sender.sendto(big, ("127.0.0.1", rx.port))
        r = rx.next(timeout=2.0)
        assert r.data == big and r.frame.fr == 1
        assert rx.stats().oversize == 1 and rx.stats().frames == 1


def test_sources_not_allowed_are_dropped_and_counted(sender):
    with Receiver(port=0, allowed_sources=["127.0.0.2"]) as rx:
        sender.sendto(b"fr 1\r\n", ("127.0.0.1", rx.port))
        assert rx.next(timeout=0.3) is None
        assert wait_for(lambda: rx.stats().rejected_sources == 1)
        other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            try:
                other.bind(("127.0.0.2", 0))
            except OSError as err:
                pytest.skip(f"cannot send from 127.0.0.2 on this host ({err}); rejection was checked")
            other.sendto(b"fr 2\r\n", ("127.0.0.1", rx.port))
            r = rx.next(timeout=2.0)
            assert r.frame.fr == 2 and r.source[0] == "127.0.0.2"
            assert rx.stats().rejected_sources == 1 and rx.stats().frames == 1
        finally:
            other.close()


def test_bad_datagrams_are_counted_and_never_stop_the_receiver(sender):
    rng = random.Random(3)
    with Receiver(port=0) as rx:
        sender.sendto(b"\x00\xffnot dtrack", ("127.0.0.1", rx.port))
        r = rx.next(timeout=2.0)
        assert r.frame.errors and r.frame.fr is None
        good = encode(frame(5))
        for _ in range(300):
            kind = rng.random()
            if kind < 0.3:
                data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 400)))
            elif kind < 0.6:
                data = good[:rng.randrange(len(good))]
            else:
                pos = rng.randrange(len(good))
                data = good[:pos] + rng.choice([b"[", b"]", b"nan", b"\xff", b"1e999", b"\0"]) + good[pos:]
            sender.sendto(data, ("127.0.0.1", rx.port))
        time.sleep(0.2)
        sender.sendto(encode(frame(99)), ("127.0.0.1", rx.port))
        assert wait_for(lambda: rx.latest() is not None and rx.latest().frame.fr == 99)
        assert rx.running and rx.error is None
        s = rx.stats()
        assert s.parse_errors >= 1 and s.error_frames >= 1 and s.datagrams == 302


def test_lost_and_reacquired_with_real_time(sender):
    events = []
    with Receiver(port=0, lost_after=0.1, on_event=events.append) as rx:
        sender.sendto(b"fr 1\r\n", ("127.0.0.1", rx.port))
        assert wait_for(lambda: len(events) == 2, timeout=2.0)
        assert [e.kind for e in events] == ["acquired", "lost"]
        assert 0.1 < events[1].time - events[0].time < 0.5
        assert not rx.stats().tracking
        sender.sendto(b"fr 2\r\n", ("127.0.0.1", rx.port))
        assert wait_for(lambda: len(events) == 3)
        assert events[2].kind == "reacquired" and rx.stats().tracking


def test_stop_is_clean_and_prompt():
    rx = Receiver(port=0, lost_after=5.0).start()
    results = []
    waiter = threading.Thread(target=lambda: results.append(rx.next(timeout=10.0)))
    waiter.start()
    time.sleep(0.05)
    start = time.monotonic()
    rx.stop()
    waiter.join(2.0)
    assert time.monotonic() - start < 0.5
    assert results == [None] and not rx.running and not waiter.is_alive()
    rx.stop()  # twice is fine
    # the port is free again
    open_socket(port=0).close()


def test_callback_errors_do_not_stop_the_thread(sender):
    def broken(_):
        raise RuntimeError("consumer bug")
    with Receiver(port=0, on_frame=broken) as rx:
        for fr in (1, 2):
            sender.sendto(f"fr {fr}\r\n".encode(), ("127.0.0.1", rx.port))
            assert rx.next(timeout=2.0).frame.fr == fr
        assert wait_for(lambda: rx.callback_errors == 2) and rx.running


def test_stateful_firewall_datagram_goes_from_the_data_port():
    controller = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    controller.bind(("127.0.0.1", 0))
    controller.settimeout(2.0)
    try:
        with Receiver(port=0, firewall_to=("127.0.0.1", controller.getsockname()[1])) as rx:
            data, source = controller.recvfrom(100)
            assert data == FIREWALL_PAYLOAD and source[1] == rx.port
            # the "controller" answers from the port it was contacted on: data flows back
            controller.sendto(b"fr 3\r\n", source)
            assert rx.next(timeout=2.0).frame.fr == 3
    finally:
        controller.close()


def test_multicast_on_loopback(sender):
    group = "239.255.42.99"
    try:
        rx = Receiver(port=0, multicast_group=group, interface="127.0.0.1")
    except OSError as err:
        pytest.skip(f"kernel refuses to join {group} on 127.0.0.1: {err}")
    with rx:
        sender.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton("127.0.0.1"))
        sender.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
        sender.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
        try:
            sender.sendto(encode(frame(7)), (group, rx.port))
        except OSError as err:
            pytest.skip(f"cannot send to {group} via loopback: {err}")
        r = rx.next(timeout=1.0)
        if r is None:
            pytest.skip("multicast datagram not looped back by this kernel (no route on lo)")
        assert r.frame == frame(7)


def test_not_a_multicast_group_is_refused():
    with pytest.raises(ValueError, match="10.0.0.1 is not an IPv4 multicast address"):
        Receiver(port=0, multicast_group="10.0.0.1")


# ---- forged and wrapping frame counters (pure) -----------------------------------------

def test_monitor_forged_counter_is_a_resync_not_missing_frames():
    m = StreamMonitor()
    for k in range(10):
        m.observe(100 + k, 1.0 + k / 60)
    m.observe(999999999, 1.0 + 10 / 60)       # forged
    m.observe(110, 1.0 + 11 / 60)             # the real stream again
    m.observe(111, 1.0 + 12 / 60)
    s = m.stats
    assert s.missing_frames == 0 and s.gaps == 0
    assert s.resyncs == 1 and s.out_of_order == 1
    assert s.last_fr == 111


def test_monitor_counter_wraps_at_32_bits_without_a_gap():
    m = StreamMonitor()
    t = 0.0
    for fr in (2**32 - 2, 2**32 - 1, 0, 1, 3):
        m.observe(fr, t)
        t += 1 / 60
    s = m.stats
    assert (s.gaps, s.missing_frames, s.out_of_order, s.resyncs) == (1, 1, 0, 0)


def test_monitor_gap_after_silence_is_bounded_by_elapsed_time():
    m = StreamMonitor()
    m.observe(1000, 0.0)
    m.observe(1000 + 300, 1.0)                # 1 s of silence at 300 Hz: plausible
    m.observe(1300 + 10**7, 1.01)             # not plausible within 10 ms
    s = m.stats
    assert (s.gaps, s.missing_frames, s.resyncs) == (1, 299, 1)


# ---- source filtering across address families -----------------------------------------

def _ipv6_loopback() -> bool:
    try:
        with socket.socket(socket.AF_INET6, socket.SOCK_DGRAM) as s:
            s.bind(("::1", 0))
        return True
    except OSError:
        return False


@pytest.mark.skipif(not _ipv6_loopback(), reason="no IPv6 loopback on this host")
def test_dual_stack_receiver_with_v4_mapped_and_v6_entries(sender):
    with Receiver(port=0, interface="::", allowed_sources=["::ffff:127.0.0.1"]) as rx:
        sender.sendto(encode(frame(5)), ("127.0.0.1", rx.port))
        r = rx.next(timeout=2.0)
        assert r is not None and r.frame.fr == 5
        with socket.socket(socket.AF_INET6, socket.SOCK_DGRAM) as tx6:
            tx6.sendto(encode(frame(6)), ("::1", rx.port))
            assert wait_for(lambda: rx.stats().rejected_sources == 1)
    with Receiver(port=0, interface="::", allowed_sources=["::1", "localhost"]) as rx:
        with socket.socket(socket.AF_INET6, socket.SOCK_DGRAM) as tx6:
            tx6.sendto(encode(frame(7)), ("::1", rx.port))
            r = rx.next(timeout=2.0)
            assert r is not None and r.frame.fr == 7


def test_a_v4_mapped_entry_matches_a_v4_sender(sender):
    with Receiver(port=0, allowed_sources=["::ffff:127.0.0.1"]) as rx:
        sender.sendto(encode(frame(9)), ("127.0.0.1", rx.port))
        r = rx.next(timeout=2.0)
        assert r is not None and r.frame.fr == 9 and rx.stats().rejected_sources == 0


def test_a_host_name_entry_is_resolved(sender):
    with Receiver(port=0, allowed_sources=["localhost"]) as rx:
        sender.sendto(encode(frame(3)), ("127.0.0.1", rx.port))
        r = rx.next(timeout=2.0)
        assert r is not None and r.frame.fr == 3


def test_an_unresolvable_entry_is_a_clear_error_before_any_socket():
    from vrfighter.drivers.sources import AllowedHostsError
    with pytest.raises(AllowedHostsError, match=r"allowed_hosts\[1\]: host 'no-such-host.invalid'"):
        Receiver(port=0, allowed_sources=["127.0.0.1", "no-such-host.invalid"])
