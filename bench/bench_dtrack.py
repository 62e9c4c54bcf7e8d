"""DTrack driver: parse time, receiver throughput at 1 kHz, send-to-available latency.

Figures (no data directory needed):

- ``dtrack_parse_ns``: median time of :func:`vrfighter.drivers.dtrack.parse` on a typical datagram
  (``fr``, ``ts``, ``6dcal``, one ``6d``, five ``3d``), goal <= 20 µs. Beside it
  ``dtrack_naive_parse_ns``: a naive split-and-float parser in the same process (no validation,
  no error positions, no typed records), the floor a Python parser starts from, and
  ``python_float_ns``: one ``float()`` call, to compare machines.
- ``receiver_1khz_received_pct``: datagrams the :class:`vrfighter.drivers.receiver.Receiver` thread took
  from the socket / datagrams sent, for 1,000 datagrams/s over loopback (2 s; 1 s with
  ``quick``), with ``receiver_1khz_parsed_pct`` the share it parsed (the rest were superseded
  by a newer datagram queued behind them, by design).
- ``flood_real_delivered_pct``: real frames (60 Hz from 127.0.0.1) the receiver delivered to
  its consumer while 20,000 garbage datagrams/s (random bytes and forged DTrack frames with
  ``fr 999999999``) came from 127.0.0.2, the receiver allowing only 127.0.0.1 (goal >= 99 %);
  ``flood_forged_delivered`` (goal 0).
- ``dtrack_worst_crafted_ms``: the slowest of a set of crafted datagrams under the 32 KiB cap
  (``3d 0`` + 16k ``[]``, 2,000 markers, 5,000 bad lines, ...), goal <= 5 ms.
- ``latency_us``: median time from just before ``sendto`` to ``Receiver.next()`` returning the
  frame in a waiting consumer thread (goal <= 1 ms), and ``latency_baseline_us`` for a bare
  blocking ``recvfrom`` + ``parse`` thread in the same process.
"""

from __future__ import annotations

import re
import socket
import statistics
import threading
import time
from pathlib import Path
from typing import NamedTuple

from vrfighter.drivers.dtrack import Body, Frame, Marker, encode, parse
from vrfighter.drivers.receiver import Receiver

from .harness import Figure

FORGED_FR = 999999999

ROT = (0.911812, -0.038421, 0.408806, 0.095040, 0.988324, -0.119094, -0.399457, 0.147444, 0.904817)


def typical_datagram(fr: int = 123456) -> bytes:
    """fr, ts, 6dcal, one 6d body (the glasses) and its five markers as 3d, CR LF."""
    return encode(Frame(
        fr=fr, ts=39596.024831, bodies_calibrated=1,
        bodies=(Body(0, 1.0, (326.848, -187.216, 1609.503), (-160.4704, -3.6963, -7.0913), ROT),),
        markers=tuple(Marker(i, 1.0, (300.0 + 25.5 * i, -180.25, 1600.125 + i)) for i in range(1, 6))))


def naive_parse(data: bytes) -> dict:
    """Baseline: split lines and blocks, float() everything; no checks, no records."""
    out = {}
    for line in data.decode("ascii").splitlines():
        ident, _, rest = line.partition(" ")
        if ident in ("fr", "6dcal"):
            out[ident] = int(rest)
        elif ident == "ts":
            out[ident] = float(rest)
        elif ident in ("6d", "3d"):
            n, _, blocks = rest.partition(" ")
            out[ident] = [[float(x) for x in b.split()]
                          for b in re.split(r"\] ?\[", blocks.strip()[1:-1])] if int(n) else []
    return out


def _per_call(fns: dict, calls: int, repeats: int) -> dict:
    """Median seconds per call of each function, batches of ``calls`` calls interleaved over
    ``repeats`` rounds so that a busy machine slows all of them alike."""
    times = {name: [] for name in fns}
    for round_ in range(repeats + 1):
        for name, fn in fns.items():
            start = time.perf_counter()
            for _ in range(calls):
                fn()
            if round_:  # round 0 warms up
                times[name].append((time.perf_counter() - start) / calls)
    return {name: statistics.median(t) for name, t in times.items()}


def _throughput(seconds: float, rate: float = 1000.0) -> tuple[int, int, int]:
    """(sent, taken from the socket, parsed) for ``rate`` datagrams/s during ``seconds``."""
    taken = [0]

    def count(data, arrival, source):
        taken[0] += 1

    with Receiver(port=0, on_datagram=count, lost_after=1.0) as rx, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        target = ("127.0.0.1", rx.port)
        n = int(seconds * rate)
        datagrams = [typical_datagram(k) for k in range(1, n + 1)]
        start = time.perf_counter()
        for k, data in enumerate(datagrams):
            wait = start + k / rate - time.perf_counter()
            if wait > 0:
                time.sleep(wait)  # no spinning: the sender shares the GIL with the receiver thread
            tx.sendto(data, target)
        deadline = time.monotonic() + 1.0
        while taken[0] < n and time.monotonic() < deadline:
            time.sleep(0.005)
        stats = rx.stats()
    return n, taken[0], stats.frames


class FloodResult(NamedTuple):
    """What :func:`flood` saw: real frames sent and delivered (each ``fr`` once), forged frames
    delivered, garbage datagrams sent, and the receiver's rejected-source count."""

    real_sent: int
    real_delivered: int
    forged_delivered: int
    garbage_sent: int
    rejected: int
    missing_frames: int


def flood(seconds: float = 5.0, garbage_rate: float = 20000.0, real_rate: float = 60.0,
          garbage_from: str = "127.0.0.2") -> FloodResult:
    """The real stream from 127.0.0.1 and garbage from ``garbage_from`` to a receiver that
    allows only 127.0.0.1; counts what its consumer (``on_frame``, every parsed frame) gets.
    Loopback only; bounded by ``seconds``."""
    import random
    delivered, forged = set(), [0]

    def on_frame(received):
        fr = received.frame.fr
        if fr == FORGED_FR or fr is None or fr > 10**6:
            forged[0] += 1
        else:
            delivered.add(fr)

    rng = random.Random(18)
    junk = [encode(Frame(fr=FORGED_FR, bodies_calibrated=1, bodies=(
        Body(0, 1.0, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0), ROT),)))] + [
        bytes(rng.randrange(256) for _ in range(rng.randrange(1, 400))) for _ in range(15)]
    stop = threading.Event()
    garbage_sent = [0]
    with Receiver(port=0, allowed_sources=["127.0.0.1"], on_frame=on_frame, lost_after=1.0) as rx, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as bad:
        bad.bind((garbage_from, 0))
        target = ("127.0.0.1", rx.port)

        def spray():
            burst = max(1, int(garbage_rate / 200))  # every 5 ms
            start = time.perf_counter()
            k = 0
            while not stop.is_set():
                for _ in range(burst):
                    try:
                        bad.sendto(junk[k % len(junk)], target)
                    except OSError:
                        pass
                    k += 1
                wait = start + k / garbage_rate - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)
            garbage_sent[0] = k

        sprayer = threading.Thread(target=spray, daemon=True)
        sprayer.start()
        n = int(seconds * real_rate)
        start = time.perf_counter()
        for fr in range(1, n + 1):
            wait = start + fr / real_rate - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            tx.sendto(typical_datagram(fr), ("127.0.0.1", rx.port))
        time.sleep(0.2)
        stop.set()
        sprayer.join(2.0)
        stats = rx.stats()
    return FloodResult(n, len(delivered), forged[0], garbage_sent[0], stats.rejected_sources,
                       stats.missing_frames)


CRAFTED = {
    "3d 0 + 16k []": b"3d 0 " + b"[]" * 16000,
    "2,000 markers": b"fr 1\r\n3d 2000 " + b"[1 1.0][1 2 3]" * 2000,
    "1 marker + 2,300 extra blocks": b"fr 1\r\n3d 1 [1 1.0][1 2 3]" + b"[1 1.0][1 2 3]" * 2300,
    "5,400 bad lines": b"fr 1\r\n" + b"6d x\r\n" * 5400,
    "16k unknown lines": b"x\n" * 16000,
    "800 bodies with extra values": b"fr 1\r\n6d 1000 " + b"[0 1 5][1 2 3 4 5 6][1 0 0 0 1 0 0 0 1]" * 800,
    "16k open brackets": b"fr 1\r\n6d 0 " + b"[" * 16000 + b"]" * 16000,
}


def worst_crafted(repeats: int = 3) -> tuple[str, float]:
    """(name, seconds) of the slowest crafted datagram, best of ``repeats`` each."""
    worst = ("", 0.0)
    for name, data in CRAFTED.items():
        best = float("inf")
        for _ in range(repeats):
            start = time.perf_counter()
            parse(data)
            best = min(best, time.perf_counter() - start)
        worst = max(worst, (name, best), key=lambda x: x[1])
    return worst


def _latency_ours(samples: int, spacing: float) -> list[float]:
    got = []
    with Receiver(port=0, lost_after=5.0) as rx, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        target = ("127.0.0.1", rx.port)
        for k in range(samples + 5):
            data = typical_datagram(k + 1)
            sent = [0.0]
            done = threading.Event()

            def consume():
                r = rx.next(timeout=1.0)
                if r is not None:
                    got.append(time.monotonic() - sent[0])
                done.set()

            consumer = threading.Thread(target=consume)
            consumer.start()
            time.sleep(spacing)  # the consumer is waiting in next()
            sent[0] = time.monotonic()
            tx.sendto(data, target)
            done.wait(1.0)
            consumer.join()
    return got[5:]


def _latency_baseline(samples: int, spacing: float) -> list[float]:
    got = []
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(1.0)
    with rx, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        target = rx.getsockname()
        for k in range(samples + 5):
            sent = [0.0]

            def consume():
                try:
                    data, _ = rx.recvfrom(32769)
                except socket.timeout:
                    return
                parse(data)
                got.append(time.monotonic() - sent[0])

            consumer = threading.Thread(target=consume)
            consumer.start()
            time.sleep(spacing)
            sent[0] = time.monotonic()
            tx.sendto(typical_datagram(k + 1), target)
            consumer.join()
    return got[5:]


def run(data_dir: Path | None = None, quick: bool = False) -> list[Figure]:
    """Measure and return the figures (data_dir is not used)."""
    data = typical_datagram()
    calls, repeats = (500, 5) if quick else (2000, 9)
    text = "1500.250"
    per_call = _per_call({"ours": lambda: parse(data), "naive": lambda: naive_parse(data),
                          "float": lambda: float(text)}, calls, repeats)
    ours, naive, one_float = per_call["ours"], per_call["naive"], per_call["float"]
    sent, taken, parsed = _throughput(1.0 if quick else 2.0)
    samples = 60 if quick else 200
    fl = flood(2.0 if quick else 5.0)
    crafted_name, crafted = worst_crafted()
    lat = sorted(_latency_ours(samples, 0.003))
    base = sorted(_latency_baseline(samples, 0.003))

    def p95(values):
        return values[int(0.95 * (len(values) - 1))] if values else float("nan")

    return [
        Figure("dtrack_parse_ns", ours * 1e9, "ns",
               f"median, typical datagram ({len(data)} B: fr ts 6dcal, one 6d, five 3d); goal <= 20,000"),
        Figure("dtrack_naive_parse_ns", naive * 1e9, "ns",
               f"baseline split+float parser, same datagram, same process (ours / naive = {ours / naive:.2f})"),
        Figure("python_float_ns", one_float * 1e9, "ns", "one float('1500.250') on this machine"),
        Figure("receiver_1khz_received_pct", 100.0 * taken / sent, "%",
               f"{taken} of {sent} datagrams at 1,000/s taken from the socket by the receiver thread"),
        Figure("receiver_1khz_parsed_pct", 100.0 * parsed / sent, "%",
               f"{parsed} parsed; the other {taken - parsed} were superseded by a newer queued datagram"),
        Figure("flood_real_delivered_pct", 100.0 * fl.real_delivered / fl.real_sent, "%",
               f"{fl.real_delivered} of {fl.real_sent} real 60 Hz frames delivered with "
               f"{fl.garbage_sent:,} garbage datagrams from 127.0.0.2 ({fl.rejected:,} rejected unparsed); "
               "goal >= 99"),
        Figure("flood_forged_delivered", float(fl.forged_delivered), "",
               f"forged frames delivered (goal 0); missing_frames read {fl.missing_frames}"),
        Figure("dtrack_worst_crafted_ms", crafted * 1e3, "ms",
               f"slowest crafted datagram under 32 KiB: {crafted_name}; goal <= 5"),
        Figure("latency_us", statistics.median(lat) * 1e6 if lat else None, "us",
               f"median send -> Receiver.next() returns, {len(lat)} samples, p95 {p95(lat) * 1e6:.0f} us; "
               "goal <= 1,000"),
        Figure("latency_baseline_us", statistics.median(base) * 1e6 if base else None, "us",
               f"bare blocking recvfrom + parse thread, p95 {p95(base) * 1e6:.0f} us"),
    ]


if __name__ == "__main__":
    import sys
    for f in run(quick="--quick" in sys.argv):
        value = "n/a" if f.value is None else f"{f.value:,.1f}"
        print(f"{f.name:<28} {value:>12} {f.unit:<4} {f.detail}")
