"""drivers.dtrack.health: the tracker-health state machine on synthetic times (silent at
start, silent later, back, rate, markers, st, ts2 delay, the alarm text)."""

from __future__ import annotations

import pytest

from vrfighter.drivers.dtrack import Frame, Marker, SystemStatus, Ts2
from vrfighter.drivers.dtrack.health import HealthEvent, TrackerHealth


def _frame(fr, markers=3, latency_us=None, st=None):
    return Frame(fr=fr, markers=tuple(Marker(i, 1.0, (0.0, 0.0, 0.0)) for i in range(markers)),
                 ts2=None if latency_us is None else Ts2(1700000000, 0, latency_us), status=st)


def test_silent_when_nothing_arrives_within_2_s_of_start():
    h = TrackerHealth(started=100.0, port=5000, interface="192.168.1.5", allowed="192.168.1.20")
    assert h.check(101.9) is None
    assert h.status(101.0).state == "waiting"
    event = h.check(102.0)
    assert event.kind == "tracker_silent" and event.time == 102.0
    for words in ("within 2.0 s of start", "UDP port 5000", "192.168.1.5", "192.168.1.20",
                  "not measuring", "firewall", "port", "allow-list"):
        assert words in event.message, words
    assert h.check(103.0) is None          # once per silence
    assert h.status(103.0).state == "silent" and not h.ever_received
    back = h.datagram(103.5, _frame(1))
    assert back.kind == "tracker_back" and "UDP port 5000" in back.message
    assert h.ever_received and h.status(103.6).state == "ok"


def test_silent_after_1_s_without_data_and_back_again():
    h = TrackerHealth(started=0.0, port=5001)
    t = 0.5
    events = []
    for k in range(60):                    # 60 Hz for 1 s
        events.append(h.datagram(t, _frame(k)))
        events.append(h.check(t))
        t += 1 / 60
    assert not any(events)
    s = h.status(t)
    assert s.state == "ok" and 55 <= s.rate_hz <= 61 and s.markers == 3
    assert h.check(t + 0.9) is None
    silent = h.check(t + 1.05)
    assert silent.kind == "tracker_silent" and "no tracker data for 1.1 s" in silent.message
    assert "all interfaces" in silent.message
    assert h.status(t + 1.2).rate_hz == 0.0
    back = h.datagram(t + 2.0, _frame(99))
    assert back == HealthEvent("tracker_back", t + 2.0,
                               "tracker data back on UDP port 5001 (after 2.0 s of silence)")
    assert h.silences == 1


def test_status_reports_st_markers_and_ts2_delay():
    h = TrackerHealth(started=0.0, port=5000)
    st = SystemStatus(general=(4, 1, 7), messages=(0, 1, 0, 2, 3))
    h.datagram(0.1, Frame(fr=1, status=st, ts2=Ts2(1700000000, 5, 1250)))
    s = h.status(0.2)
    assert s.markers == 7                  # from st when there is no 3d line
    assert s.st == {"cameras": 4, "bodies": 1, "markers": 7, "camera_errors": 0,
                    "camera_warnings": 1, "errors": 0, "warnings": 2, "infos": 3}
    assert s.latency_ms == pytest.approx(1.25)
    h.datagram(0.2, _frame(2, markers=5))
    assert h.status(0.3).markers == 5
    summary = h.summary(0.3)
    assert summary["port"] == 5000 and summary["ever_received"] and summary["state"] == "ok"


def test_no_ts2_no_st_means_none():
    h = TrackerHealth(started=0.0, port=5000)
    h.datagram(0.1, _frame(1))
    s = h.status(0.2)
    assert s.st is None and s.latency_ms is None


def test_bad_limits_are_refused():
    with pytest.raises(ValueError):
        TrackerHealth(started=0.0, port=5000, silence=0)
