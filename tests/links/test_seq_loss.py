"""Packet loss from the MAVLink sequence numbers (issue 14 §3, the link quality on the dashboard):
the pure counter on its own, then the real driver through the fault proxy losing 20 % of the
datagrams, and directly (no loss)."""

from __future__ import annotations

from drivers.faults.udp import ProxySpec
from drivers.mavlink.seqloss import SeqLoss
from tests.links.test_duplicated_link import _through_proxy


def test_gaps_count_as_lost_wrap_and_reorder_do_not():
    q = SeqLoss()
    for seq in (250, 251, 253, 0, 1):  # 252 lost, then 254 and 255 lost across the wrap
        q.see(1, 1, seq)
    assert q.lost == 3 and q.received == 5
    assert q.see(1, 1, 0) == 0  # a step back (an overtaken frame, a restart): no loss counted
    assert q.see(1, 1, 1) == 0 and q.lost == 3
    assert q.see(2, 1, 77) == 0  # another component has its own counter
    assert abs(q.fraction() - 3 / 11) < 1e-12


def test_loss_through_the_proxy_is_measured_by_the_driver():
    h, stats, _ = _through_proxy(ProxySpec(loss=0.2, seed=7), 4.0)
    assert stats.lost > 50
    assert h.packets_lost is not None and h.packets_seen > 200
    frac = h.packets_lost / (h.packets_lost + h.packets_seen)
    assert 0.1 < frac < 0.3, (frac, h.packets_lost, h.packets_seen)


def test_no_loss_without_the_proxy_losing():
    h, _, _ = _through_proxy(ProxySpec(seed=7), 3.0)
    assert h.packets_seen > 100 and h.packets_lost is not None
    assert h.packets_lost <= 0.01 * h.packets_seen, (h.packets_lost, h.packets_seen)
