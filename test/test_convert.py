"""Stamps and periods of the contract (fjr_msgs_py/convert.py), through rosbags' CDR too."""

from __future__ import annotations

from contract_cases import CLS, _cdr, _cdr_ns
from hypothesis import given, settings
from hypothesis import strategies as st
from message_reference import make_clock
import pytest

from fjr_msgs_py import contract as c
from fjr_msgs_py.convert import NS_PER_S, make_time, period_ns, stamp_to_ns
from fjr_msgs_py.errors import ContractError

# -- stamps and periods ------------------------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(ns=st.integers(0, 2**63))
def test_stamp_round_trip(ns: int) -> None:
    t = make_time(CLS, ns)
    assert 0 <= t.nanosec < NS_PER_S
    assert t.sec * NS_PER_S + t.nanosec == ns
    assert stamp_to_ns(t) == ns


@settings(max_examples=100, deadline=None)
@given(ns=_cdr_ns)
def test_stamp_round_trip_through_cdr(ns: int) -> None:
    t = _cdr(make_time(CLS, ns), 'builtin_interfaces/msg/Time')
    assert stamp_to_ns(t) == ns
    clock = _cdr(make_clock(CLS, ns), c.CLOCK_TYPE)
    assert stamp_to_ns(clock.clock) == ns


@pytest.mark.parametrize('ns', [-1, -NS_PER_S, -(2**40)])
def test_negative_stamp_rejected(ns: int) -> None:
    with pytest.raises(ContractError, match='negative'):
        make_time(CLS, ns)


@pytest.mark.parametrize(
    'eps,ns',
    [
        (0.01, 10_000_000),
        (0.005, 5_000_000),
        (0.001, 1_000_000),
        (0.0005, 500_000),
        (1.0, NS_PER_S),
        (1e-9, 1),
    ],
)
def test_period_ns_exact(eps: float, ns: int) -> None:
    p = period_ns(eps)
    assert type(p) is int and p == ns
    # stamps t_k = k * period_ns are integers: step 20 s / eps lands exactly on 20 s
    k = round(20.0 / eps) if eps >= 1e-4 else 0
    if k:
        assert k * p == 20 * NS_PER_S


@pytest.mark.parametrize('eps', [0.0, -0.001, 1e-10, 4.9e-10])
def test_period_ns_rejects_non_positive(eps: float) -> None:
    with pytest.raises(ContractError):
        period_ns(eps)
