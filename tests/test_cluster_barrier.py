"""The swap barrier and membership as a pure state machine (no sockets, the time given)."""

from __future__ import annotations

from vrfighter.runtime.cluster.barrier import Event, SwapBarrier, SwapLog
from vrfighter.runtime.cluster.protocol import NodeMessage, Swap


def hello(name, inst=1):
    return NodeMessage("hello", name, inst, screens=(name,))


def ready(name, frame, inst=1):
    return NodeMessage("ready", name, inst, frame=frame)


def names(out, kind):
    return [o.node for o in out if isinstance(o, Event) and o.name == kind]


def swaps(out):
    return [o for o in out if isinstance(o, Swap)]


def barrier_with(*nodes, now=1.0, **kw):
    b = SwapBarrier(deadline_s=0.008, lost_after_s=0.4, **kw)
    for n in nodes:
        b.receive(hello(n), now)
        b.receive(ready(n, 0), now)
    return b


def test_nodes_join_and_take_part_after_their_first_ready():
    b = SwapBarrier()
    out = b.receive(hello("front"), 0.0)
    assert names(out, "node_joined") == ["front"]
    assert swaps(b.open(1, 0.01)) == [Swap(1, (), "all")]       # not in the barrier yet: nothing to wait for
    out = b.receive(ready("front", 1), 0.011)
    assert names(out, "node_ready") == ["front"]
    assert swaps(b.open(2, 0.02)) == []                          # now frame 2 waits for it


def test_release_when_all_ready_before_the_deadline():
    b = barrier_with("a", "b", "c")
    assert swaps(b.open(5, 1.0)) == []
    assert swaps(b.receive(ready("a", 5), 1.001)) == []
    assert swaps(b.receive(ready("c", 5), 1.002)) == []
    assert swaps(b.receive(ready("b", 5), 1.003)) == [Swap(5, (), "all")]
    assert swaps(b.tick(1.02)) == []


def test_deadline_releases_and_marks_the_missing_node_late():
    b = barrier_with("a", "b")
    b.open(5, 1.0)
    b.receive(ready("a", 5), 1.001)
    assert swaps(b.tick(1.007)) == []
    out = b.tick(1.0081)
    assert swaps(out) == [Swap(5, ("b",), "deadline")]
    assert names(out, "node_late") == ["b"]
    assert b.members["b"].late == 1 and b.members["a"].late == 0
    assert swaps(b.receive(ready("b", 5), 1.009)) == []          # a late ready changes nothing
    assert b.next_wakeup(1.009) <= 1.001 + 0.4 + 1e-9          # a, silent since 1.001, is next


def test_a_new_frame_supersedes_the_open_one():
    b = barrier_with("a")
    b.open(5, 1.0)
    out = b.open(6, 1.004)
    assert swaps(out) == [Swap(5, ("a",), "superseded")]
    assert b.pending.frame == 6


def test_a_silent_node_is_lost_and_stops_holding_the_frame():
    b = barrier_with("a", "b", now=0.0)
    b.receive(ready("a", 0), 0.3)
    b.open(1, 0.35)
    b.receive(ready("a", 1), 0.351)
    out = b.tick(0.4001)                                          # b silent since t = 0
    assert names(out, "node_lost") == ["b"] and swaps(out) == [Swap(1, (), "lost")]
    assert set(b.members) == {"a"}


def test_a_node_loading_its_renderer_gets_a_grace_period():
    b = SwapBarrier(lost_after_s=0.4, join_grace_s=5.0)
    b.receive(hello("a"), 0.0)
    assert names(b.tick(3.0), "node_lost") == []
    assert names(b.tick(5.01), "node_lost") == ["a"]


def test_a_restarted_node_is_lost_then_joined_again():
    b = barrier_with("a", "b")
    out = b.receive(hello("a", inst=2), 0.1)
    assert names(out, "node_lost") == ["a"] and names(out, "node_joined") == ["a"]
    assert out[0].fields["reason"] == "restarted"
    assert b.members["a"].inst == 2 and not b.members["a"].in_barrier


def test_bye_leaves_at_once():
    b = barrier_with("a", "b")
    b.open(3, 1.0)
    b.receive(ready("b", 3), 1.001)
    out = b.receive(NodeMessage("bye", "a", 1), 1.002)
    assert names(out, "node_lost") == ["a"] and swaps(out) == [Swap(3, (), "lost")]


def test_barrier_off_releases_every_frame_at_once():
    b = barrier_with("a", enabled=False)
    assert swaps(b.open(4, 1.0)) == [Swap(4, (), "all")]


def test_swap_log_skew_and_same_frame():
    log = SwapLog()
    log.released(Swap(10))
    log.released(Swap(11, ("b",), "deadline"))
    log.add("a", (10, 10, 5.0000), 0.0003)
    log.add("b", (10, 10, 5.0004), 0.0005)
    log.add("a", (11, 11, 5.0170))
    log.add("b", (10, 11, 5.0171))                                # b showed an old frame at swap 11
    log.add("a", (12, 12, 5.0330))                                # b did not report 12
    (f10, skew10, same10, on_time10), (f11, _, same11, on_time11) = log.swaps(2)
    assert (f10, same10, on_time10, f11, same11, on_time11) == (10, True, True, 11, False, False)
    assert abs(skew10 - 0.0004) < 1e-9
    assert log.latencies_s == [0.0003, 0.0005]


def test_a_node_that_joined_after_the_frame_opened_does_not_make_its_swap_on_time():
    b = SwapBarrier(deadline_s=0.008, lost_after_s=0.4)
    b.receive(ready("a", 1), 0.0)
    b.open(2, 0.01)
    out = b.open(3, 0.02)
    out += b.receive(ready("a", 3), 0.021)
    released = [x for x in out if isinstance(x, Swap) and x.frame == 3]
    assert released and released[0].expected == ("a",)
    log = SwapLog()
    log.released(released[0])
    log.add("a", (3, 3, 1.0))
    log.add("c", (2, 3, 1.001))                 # c joined late: it showed its own older frame at swap 3
    [(_, _, same, on_time)] = log.swaps(2)
    assert not same and not on_time
