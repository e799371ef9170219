"""A dashboard request is closed by the tick that applies it, in that tick's transaction, never before.

Before, the bridge closed a request as "queued" when it put it in the runtime's queue: a runtime killed
between that and its next tick lost a request the page already showed as handled.
"""

from __future__ import annotations

import asyncio

import pytest

from pbrlab import get_scenario
from pbrlab.live.config import RuntimeConfig
from pbrlab.live.historian import Audit, DuplicateTickError, Historian, utc_now
from pbrlab.live.memory import MemoryPlant, MemoryTransport
from pbrlab.live.requests import forward, history, pending, submit
from pbrlab.live.runtime import OperatorAction, run
from pbrlab.registry import get_kind

from .test_runtime import SEED, Once, rows_of

POLL = 0.01  # s between two looks of the bridge


async def bridge_once(db, polls: int = 10) -> list[OperatorAction]:
    """Run a fresh bridge (as a new runtime process would) for ``polls`` polls; return what it queued."""
    q: asyncio.Queue = asyncio.Queue()
    task = asyncio.create_task(forward(db, q, OperatorAction, poll=POLL))
    try:
        await asyncio.sleep(POLL * polls)
    finally:
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
    return [q.get_nowait() for _ in range(q.qsize())]


def test_the_tick_closes_the_request_it_applies_and_nothing_earlier_does(tmp_path):
    plant = MemoryPlant(get_scenario("light-step"), seed=SEED)
    h = Historian(tmp_path / "run.sqlite", meta={"controller": "pi"})
    rid = submit(h.path, "ann", "reference", 0.3)

    async def body():
        first = await bridge_once(h.path)  # polled ten times: queued once, still pending in the file
        assert [(a.action, a.value, a.who, a.request) for a in first] == [("reference", 0.3, "ann", rid)]
        assert [r.id for r in pending(h.path)] == [rid]
        again = await bridge_once(h.path)  # the runtime died before a tick: a new one queues it again
        assert [a.request for a in again] == [rid]
        q: asyncio.Queue = asyncio.Queue()
        for a in again:
            q.put_nowait(a)
        await asyncio.wait_for(run(MemoryTransport(plant), get_kind("pi").make(), h, RuntimeConfig(), ticks=3,
                                   operator=q), 60)
        return await bridge_once(h.path)

    after = asyncio.run(asyncio.wait_for(body(), 60))
    assert after == [] and pending(h.path) == []
    (req,) = history(h.path)
    assert req.result == "applied at k=0"
    assert [(a.k, a.who, a.action, a.new) for a in h.audit() if a.who == "ann"] == [(0, "ann", "reference", "0.3")]
    assert plant.reference == 0.3 and rows_of(h)[0].y_ref == 0.3
    h.close()


def test_a_tick_not_stored_leaves_its_requests_pending(tmp_path):
    h = Historian(tmp_path / "run.sqlite")
    plant = MemoryPlant(get_scenario("light-step"), seed=SEED)
    asyncio.run(asyncio.wait_for(run(MemoryTransport(plant), get_kind("pi").make(), h, RuntimeConfig(), ticks=1),
                                 60))
    (row,) = h.ticks()
    a, b = submit(h.path, "ann", "mode", "manual"), submit(h.path, "bob", "reference", 0.5)
    with pytest.raises(DuplicateTickError):  # k = 0 again: the whole transaction is rolled back
        h.record(row, state=None, audit=[Audit(0, 0.0, utc_now(), "ann", "mode", "auto", "manual", request=a)])
    assert [r.id for r in pending(h.path)] == [a, b]
    refused = Audit(1, 0.1, utc_now(), "bob", "reference", "0.38", "refused 0x803C0000 (0.5)", request=b)
    h.add_events(audit=[refused])
    assert [(r.id, r.result) for r in history(h.path)] == [(a, None), (b, "refused at k=1: 0x803C0000 (0.5)")]
    h.close()


@pytest.mark.parametrize("request_id", [True, "1", 1.0, 0, -3, 2**63])
def test_an_operator_action_with_a_bad_request_id_is_refused_up_front(request_id):
    # a bool closed request 1; a string or float made the tick's record fail and the run stop; 2^63 overflowed
    with pytest.raises(ValueError, match=r"^request = .* is not allowed; allowed: None or a request id"):
        OperatorAction("reference", 0.3, "ann", request_id)


def test_a_manual_d_never_written_is_audited_refused_not_kept_for_later(tmp_path):
    # Before, a second manual D in one tick dropped the first without a word, and one left over when the plant
    # switched to auto in that tick was written, stale, the next time the operator chose manual.
    q: asyncio.Queue = asyncio.Queue()
    plant = MemoryPlant(get_scenario("light-step"), seed=SEED)
    act = q.put_nowait
    hooks = {20: lambda k: (act(OperatorAction("mode", "manual", "al")), act(OperatorAction("manual-D", 0.08, "al")),
                            act(OperatorAction("manual-D", 0.09, "al", 7))),
             30: lambda k: (act(OperatorAction("manual-D", 0.1, "al", 8)), plant.operate(mode="auto")),
             40: lambda k: act(OperatorAction("mode", "manual", "al"))}
    tr = MemoryTransport(plant, tamper=Once(at=hooks))
    h = Historian(tmp_path / "run.sqlite")
    asyncio.run(asyncio.wait_for(run(tr, get_kind("pi").make(), h, RuntimeConfig(), ticks=45, operator=q), 60))
    audit = [(a.k, a.who, a.action, a.new) for a in h.audit() if a.action != "start"]
    assert audit == [(20, "al", "mode", "manual"), (20, "al", "manual-D", "refused: superseded by 0.09 of al (0.08)"),
                     (20, "al", "manual-D", "0.09"), (30, "opcua", "mode", "auto"),
                     (30, "al", "manual-D", "refused: the mode is auto at this tick (0.1)"),
                     (40, "al", "mode", "manual")]
    assert [w for w in tr.writes if w[1] == "d_target" and 40 <= w[0]] == []  # manual: nothing, 0.1 least of all
    rows = rows_of(h)
    assert all(rows[k].D_applied == 0.09 for k in range(20, 30)) and rows[40].response == "manual"
    h.close()
