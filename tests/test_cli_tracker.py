"""``vrfighter tracker listen|record`` (runtime/cli/cmd_tracker.py) over real loopback UDP, and the
recording format (drivers.recording)."""

from __future__ import annotations

import base64
import contextlib
import io
import json
import socket
import threading
import time

import pytest

from vrfighter.drivers.dtrack import Body, Flystick, Frame, Marker, encode
from vrfighter.drivers.recording import RecordingError, RecordingWriter, read_recording

ROT = (0.911812, -0.038421, 0.408806, 0.095040, 0.988324, -0.119094, -0.399457, 0.147444, 0.904817)


def cli(argv: list[str]) -> int:
    """Run ``vrfighter <argv>`` through the real command line; its exit code."""
    from vrfighter.runtime import cli as top
    return top.main(argv)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def frame(fr: int) -> Frame:
    return Frame(fr=fr, ts=39596.024831, bodies_calibrated=2,
                 bodies=(Body(0, 1.0, (326.848, -187.216, 109.503), (-160.4704, -3.6963, -7.0913), ROT),),
                 markers=(Marker(3, 1.0, (1.0, 2.0, 3.0)),),
                 flysticks_calibrated=1,
                 flysticks=(Flystick(0, -1.0, (0.0, 0.0, 0.0), (0.0,) * 9, (True, False, True), (0.5, -1.0)),))


class Run:
    """Run the CLI in a thread, capturing stdout/stderr, while the test sends datagrams."""

    def __init__(self, argv):
        self.out, self.err = io.StringIO(), io.StringIO()
        self.code = None
        self.thread = threading.Thread(target=self._main, args=(argv,), daemon=True)

    def _main(self, argv):
        with contextlib.redirect_stdout(self.out), contextlib.redirect_stderr(self.err):
            self.code = cli(argv)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.thread.join(10.0)
        assert not self.thread.is_alive(), "the command did not finish"

    def feed(self, port, frames, interval=0.02, timeout=8.0):
        """Send ``frames(k)`` for k = 1, 2, ... until the command finishes."""
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            k = 0
            deadline = time.monotonic() + timeout
            while self.thread.is_alive() and time.monotonic() < deadline:
                k += 1
                s.sendto(frames(k), ("127.0.0.1", port))
                time.sleep(interval)
        return k


# contextlib.redirect_stdout swaps sys.stdout for the whole process; the tests run the command
# in one thread at a time, so that is safe here.

def test_listen_json_lines_exactly_as_documented():
    port = free_port()
    with Run(["tracker", "listen", "--port", str(port), "--json", "--count", "3", "--timeout", "5"]) as run:
        run.feed(port, lambda k: encode(frame(k)))
    assert run.code == 0
    lines = run.out.getvalue().splitlines()
    assert len(lines) == 3
    objs = [json.loads(line) for line in lines]
    frs = [o["fr"] for o in objs]
    assert frs == sorted(frs) and len(set(frs)) == 3
    first = objs[0]
    assert first == {
        "fr": frs[0], "ts": 39596.024831,
        "bodies": [{"id": 0, "quality": 1.0, "pos_mm": [326.848, -187.216, 109.503],
                    "rot": [[0.911812, 0.09504, -0.399457], [-0.038421, 0.988324, 0.147444],
                            [0.408806, -0.119094, 0.904817]]}],
        "markers": [{"id": 3, "quality": 1.0, "pos_mm": [1.0, 2.0, 3.0]}],
        "flysticks": [{"id": 0, "quality": -1.0, "pos_mm": [0.0, 0.0, 0.0],
                       "rot": [[0.0, 0.0, 0.0]] * 3, "buttons": [True, False, True],
                       "joysticks": [0.5, -1.0]}],
        "errors": [],
        "source": first["source"],
    }
    assert first["source"].startswith("127.0.0.1:")
    assert "tracker: acquired" in run.err.getvalue()
    assert "3 frames" in run.err.getvalue() or "frames" in run.err.getvalue()


def test_listen_reports_errors_in_json():
    port = free_port()
    with Run(["tracker", "listen", "--port", str(port), "--json", "--count", "1", "--timeout", "5"]) as run:
        run.feed(port, lambda k: b"fr 1\r\n6d 1 [0 1.000][1 2 3]\r\nts nan\r\n")
    obj = json.loads(run.out.getvalue().splitlines()[0])
    assert obj["fr"] == 1 and obj["ts"] is None and obj["bodies"] == []
    assert obj["errors"] == [
        {"line": 2, "column": 21, "reason": "6d: block has 3 values, 6 needed"},
        {"line": 3, "column": 4, "reason": "ts: not a finite number: 'nan'"}]


def test_listen_text_output():
    port = free_port()
    with Run(["tracker", "listen", "--port", str(port), "--count", "1", "--timeout", "5"]) as run:
        run.feed(port, lambda k: encode(frame(41)))
    assert run.code == 0
    assert run.out.getvalue().splitlines() == [
        "fr 41  ts 39596.024831  bodies 1  markers 1  flysticks 1  errors 0",
        "  body 0  q 1.000  pos_mm 326.848 -187.216 109.503",
        "  marker 3  q 1.000  pos_mm 1.000 2.000 3.000",
        "  flystick 0  q -1.000  buttons [0, 2]  joysticks [0.5, -1.0]",
    ]


def test_listen_allow_list_drops_other_sources():
    port = free_port()
    with Run(["tracker", "listen", "--port", str(port), "--allow", "127.0.0.2", "--count", "1",
              "--timeout", "0.5"]) as run:
        run.feed(port, lambda k: encode(frame(k)), timeout=1.0)
    assert run.code == 1 and run.out.getvalue() == ""
    assert "no datagram on port" in run.err.getvalue()
    assert "from other sources" in run.err.getvalue()
    rejected = int(run.err.getvalue().split(" from other sources")[0].rsplit(", ", 1)[1].split()[0])
    assert rejected >= 1


def test_listen_timeout_and_bad_arguments():
    port = free_port()
    with Run(["tracker", "listen", "--port", str(port), "--timeout", "0.2"]) as run:
        pass
    assert run.code == 1
    with Run(["tracker", "listen", "--port", str(port), "--multicast", "10.1.2.3"]) as run:
        pass
    assert run.code == 2 and "not an IPv4 multicast address" in run.err.getvalue()


def test_record_then_read_recording(tmp_path):
    port = free_port()
    out = tmp_path / "take.jsonl"
    sent = {}

    def datagram(k):
        sent[k] = encode(frame(k))
        return sent[k]

    with Run(["tracker", "record", "--port", str(port), "--out", str(out), "--count", "5",
              "--timeout", "5"]) as run:
        run.feed(port, datagram, interval=0.02)
    assert run.code == 0
    assert "wrote 5 datagrams" in run.err.getvalue()
    rec = read_recording(out)
    assert rec.header["format"] == "vrfighter-dtrack-recording" and rec.header["port"] == port
    assert len(rec) == 5 and rec[0].t == 0.0
    frs = [int(d.data.split(b"\r\n")[0][3:]) for d in rec]
    assert [d.data for d in rec] == [sent[k] for k in frs]
    assert frs == sorted(frs)
    gaps = [b.t - a.t for a, b in zip(rec, rec[1:])]
    assert all(0.005 < g < 0.5 for g in gaps), gaps
    assert all(d.source.startswith("127.0.0.1:") for d in rec)
    assert rec.duration == rec[-1].t


def test_record_duration(tmp_path):
    port = free_port()
    out = tmp_path / "d.jsonl"
    start = time.monotonic()
    with Run(["tracker", "record", "--port", str(port), "--out", str(out), "--duration", "0.3"]) as run:
        run.feed(port, lambda k: encode(frame(k)))
    assert run.code == 0 and 0.25 < time.monotonic() - start < 3.0
    assert len(read_recording(out)) >= 3


# ---- the recording format ----------------------------------------------------------------

def test_writer_and_reader_round_trip(tmp_path):
    path = tmp_path / "r.jsonl"
    with RecordingWriter(path, port=5000, started_unix=1717000000.5) as w:
        w.write(b"fr 1\r\n", 100.0, ("10.0.0.9", 50107))
        w.write(b"\x00\xff binary", 100.0166667, "10.0.0.9:50107")
    lines = path.read_text().splitlines()
    assert json.loads(lines[0]) == {"format": "vrfighter-dtrack-recording", "version": 1,
                                    "started_unix": 1717000000.5, "port": 5000, "multicast": None}
    assert json.loads(lines[1]) == {"t": 0.0, "src": "10.0.0.9:50107",
                                    "data": base64.b64encode(b"fr 1\r\n").decode()}
    rec = read_recording(path)
    assert [(d.t, d.source, d.data) for d in rec] == [
        (0.0, "10.0.0.9:50107", b"fr 1\r\n"), (0.016667, "10.0.0.9:50107", b"\x00\xff binary")]


def test_empty_recording_has_a_header(tmp_path):
    path = tmp_path / "e.jsonl"
    RecordingWriter(path).close()
    rec = read_recording(path)
    assert len(rec) == 0 and rec.duration == 0.0 and rec.header["version"] == 1


HEADER = '{"format": "vrfighter-dtrack-recording", "version": 1, "started_unix": 0, "port": 5000}\n'


@pytest.mark.parametrize("text, line, reason", [
    ("", 1, "empty file (no header line)"),
    ('{"format": "other"}\n', 1, 'not a DTrack recording'),
    ('{"format": "vrfighter-dtrack-recording", "version": 9}\n', 1, "unsupported version 9"),
    ("not json\n", 1, "header is not JSON"),
    (HEADER + '{"t": 0, "data": "!!"}\n', 2, "'data' is not valid base64"),
    (HEADER + '{"t": 0.5, "data": ""}\n{"t": 0.2, "data": ""}\n', 3, "'t' goes backwards"),
    (HEADER + '{"t": -1, "data": ""}\n', 2, "'t' must be a non-negative number"),
    (HEADER + '{"t": "0", "data": ""}\n', 2, "'t' must be a non-negative number"),
    (HEADER + '[1, 2]\n', 2, "expected an object"),
    (HEADER + '{"t": 0}\n', 2, "'data' must be a base64 string"),
])
def test_bad_recordings_name_file_and_line(tmp_path, text, line, reason):
    path = tmp_path / "bad.jsonl"
    path.write_text(text)
    with pytest.raises(RecordingError) as info:
        read_recording(path)
    assert info.value.line == line and str(path) in str(info.value)
    assert reason in info.value.reason


def test_listen_multicast_on_loopback():
    port, group = free_port(), "239.255.42.98"
    with Run(["tracker", "listen", "--port", str(port), "--multicast", group, "--interface", "127.0.0.1",
              "--json", "--count", "2", "--timeout", "2"]) as run:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton("127.0.0.1"))
            s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            k = 0
            while run.thread.is_alive() and k < 200:
                k += 1
                try:
                    s.sendto(encode(frame(k)), (group, port))
                except OSError as err:
                    pytest.skip(f"cannot send to {group} via loopback: {err}")
                time.sleep(0.02)
    if run.code == 2:
        pytest.skip(f"kernel refuses the multicast group: {run.err.getvalue().strip()}")
    if run.code == 1:
        pytest.skip("multicast not looped back on this host")
    assert run.code == 0
    assert len(run.out.getvalue().splitlines()) == 2
