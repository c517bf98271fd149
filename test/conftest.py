"""Test-session set-up: DDS stays on loopback and this session gets a ROS_DOMAIN_ID of its own.

Set at import time, before any test starts rclpy, so every in-process node and every child
process inherits it; parallel test sessions lease different domains (fjr_bringup.rosenv).

Test tiers (markers): ``graph`` for a test that starts ROS 2 -- rclpy in this process, or
node processes -- and ``unit`` for every other test (``pytest -m unit``: quick, no DDS).
A test is ``graph`` when it uses a fixture of :data:`GRAPH_FIXTURES` (directly or through
another fixture), lies in a module of :data:`GRAPH_MODULES` or is marked so itself; a
``unit`` test that initialises rclpy fails, naming the marker.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
import os
from pathlib import Path
import signal
import subprocess
import time
from typing import Any

import pytest

from fjr_bag.bag_read import STATE_FIELDS
from fjr_bringup.rosenv import lease_domain, localhost_env

#: A test using one of these fixtures starts ROS 2 (they hand out the session's domain or an
#: initialised rclpy context).
#: Fields of a Run that hold recorded data (the state arrays, the reference, the commands).
RUN_ARRAYS = (*STATE_FIELDS, 't_ref', 'theta_d', 'theta_d_dot', 't_cmd', 'voltage')
GRAPH_FIXTURES = frozenset({'ros_domain_id', 'stream_graph', 'rclpy_context'})
#: Modules whose every test starts ROS 2 without one of those fixtures (node processes on
#: the inherited ROS_DOMAIN_ID, or rclpy contexts of their own).
GRAPH_MODULES = frozenset({'test_driver', 'test_fuzz_nodes', 'test_signals'})

if os.environ.get('FJR_READ_RUN_CHECK'):  # every bag read also by the old reader, compared
    from bag_read_reference import check_every_read_run

    check_every_read_run()

_LEASE = lease_domain()
os.environ['ROS_DOMAIN_ID'] = str(_LEASE.domain_id)
localhost_env(os.environ)


def pytest_configure(config: pytest.Config) -> None:
    """Register the test tiers."""
    config.addinivalue_line('markers', 'graph: starts ROS 2 (rclpy, nodes, node graphs)')
    config.addinivalue_line('markers', 'unit: starts no ROS 2 (every test not marked graph)')


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Mark every test ``graph`` or ``unit`` (see the module docstring)."""
    for item in items:
        module = item.module.__name__ if getattr(item, 'module', None) else ''
        if item.get_closest_marker('graph') is None and (
            GRAPH_FIXTURES & set(getattr(item, 'fixturenames', ()))
            or module.rpartition('.')[2] in GRAPH_MODULES
        ):
            item.add_marker(pytest.mark.graph)
        if item.get_closest_marker('graph') is None:
            item.add_marker(pytest.mark.unit)


@pytest.fixture(autouse=True)
def _unit_tests_start_no_rclpy(
    request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch
) -> None:
    """In a ``unit`` test, initialising an rclpy context fails (the test is ``graph``)."""
    if request.node.get_closest_marker('unit') is None:
        return
    from rclpy.context import Context

    def refuse(*args: Any, **kwargs: Any) -> None:
        pytest.fail(
            f'{request.node.nodeid} initialises rclpy: mark it graph '
            '(@pytest.mark.graph) or list it in test/conftest.py',
            pytrace=False,
        )

    monkeypatch.setattr(Context, 'init', refuse)


@pytest.fixture(scope='session')
def ros_domain_id() -> int:
    """The ROS_DOMAIN_ID of this test session."""
    return _LEASE.domain_id


#: The stream graph's publisher node publishes every contract topic: a recorder started
#: against it expects that node there (``-p`` arguments).
STREAM_PUBLISHER = 'test_stream_publisher'
STREAM_PUBLISHER_EXPECTED = [
    arg
    for role in ('states', 'reference', 'commands')
    for arg in ('-p', f'expected_publishers.{role}:={STREAM_PUBLISHER}')
]


@dataclass
class StreamGraph:
    """The test process's ROS side: a node with one publisher per stream topic.

    ``pubs`` is keyed by topic: ``/joint_states`` (sensor_msgs/JointState, one message per
    sample), ``/reference`` (trajectory_msgs/JointTrajectory windows, transient local as the
    contract has it), ``/<joint>/voltage_command`` and ``/<joint>/controller_state``.
    """

    env: dict[str, str]
    context: Any
    node: Any
    pubs: dict[str, Any]
    specs: dict[str, Any] = field(default_factory=dict)

    def renew_latched(self) -> None:
        """Replace the transient-local publishers (``/reference``) by new ones.

        A latched publisher hands its history to every subscriber that joins later; a test
        starting a new recorder calls this first, so that the recorder does not get the
        windows an earlier test published.
        """
        from fjr_ros.ros import msg_class, qos_profile

        for name, spec in self.specs.items():
            if spec.qos.transient_local:
                self.node.destroy_publisher(self.pubs[name])
                self.pubs[name] = self.node.create_publisher(
                    msg_class(spec.msgtype), name, qos_profile(spec.qos)
                )


@pytest.fixture(scope='module')
def stream_graph(ros_domain_id: int) -> Iterator[StreamGraph]:
    """Publishers of every stream topic of a 3-joint graph, in a private rclpy context.

    Stands in for plant, controllers and trajectory when a test drives a real recorder. One
    per test module: gone (and out of the graph, waited for) before the next module, whose
    node graphs would see its publishers as foreign.
    Volatile topics get a deep writer history (DDS can repair a sample lost under load);
    the latched ``/reference`` keeps the contract's QoS, as the trajectory node offers it.
    """
    import rclpy
    from rclpy.context import Context

    from fjr_bringup.rosenv import ros_env
    from fjr_msgs_py.contract import DIAGNOSTICS, ROBOT_DESCRIPTION, RUN_INFO, contract_topics
    from fjr_ros.ros import msg_class, qos_profile

    specs = [
        s
        for s in contract_topics(['joint1', 'joint2', 'joint3'])
        if s.live and s.name not in (DIAGNOSTICS, RUN_INFO, ROBOT_DESCRIPTION)
    ]
    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    node = rclpy.create_node(STREAM_PUBLISHER, context=context)
    try:
        pubs = {}
        for spec in specs:
            qos = qos_profile(spec.qos)
            if not spec.qos.transient_local:
                qos.depth = 10_000  # a deep writer history lets DDS repair a lost sample
            pubs[spec.name] = node.create_publisher(msg_class(spec.msgtype), spec.name, qos)
        yield StreamGraph(
            env=ros_env(ros_domain_id),
            context=context,
            node=node,
            pubs=pubs,
            specs={s.name: s for s in specs},
        )
    finally:
        node.destroy_node()
        context.try_shutdown()
        _wait_gone(ros_domain_id, STREAM_PUBLISHER, [s.name for s in specs])


def _wait_gone(domain_id: int, name: str, topics: list[str], timeout: float = 60.0) -> None:
    """Wait until no publisher of node ``name`` is left on ``topics`` in the graph."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    probe = rclpy.create_node('test_graph_probe', context=context)
    try:
        wait_for(
            lambda: (
                not any(
                    i.node_name == name
                    for t in topics
                    for i in probe.get_publishers_info_by_topic(t)
                )
            ),
            timeout,
            f'the publishers of {name} to leave the graph',
        )
    finally:
        probe.destroy_node()
        context.try_shutdown()


@dataclass
class RecorderProcess:
    """A recorder subprocess with its log file (and the bag directory it writes)."""

    proc: subprocess.Popen[bytes]
    log: Path
    bag: Path | None = None

    @property
    def mcap(self) -> Path:
        """The bag's MCAP file."""
        assert self.bag is not None
        return self.bag / f'{self.bag.name}.mcap'

    def output(self) -> str:
        """Everything the recorder wrote to stdout and stderr so far."""
        return self.log.read_text(errors='replace')


def stop_process(proc: subprocess.Popen, timeout: float = 30.0) -> None:
    """SIGINT a child still running, wait up to ``timeout`` [s], then SIGKILL it."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def wait_for(
    condition: Callable[[], Any], timeout: float, what: str, rec: RecorderProcess | None = None
) -> Any:
    """Poll ``condition`` until it returns something truthy, and return that.

    Fails after ``timeout`` [s] naming ``what``, or as soon as ``rec`` exits.
    """
    deadline = time.monotonic() + timeout
    while not (value := condition()):
        if time.monotonic() > deadline:
            pytest.fail(
                f'timed out after {timeout} s waiting for {what}'
                + (f':\n{rec.output()}' if rec is not None else '')
            )
        if rec is None:
            time.sleep(0.02)  # poll interval
            continue
        try:  # the poll interval doubles as a check that the recorder is still alive
            code = rec.proc.wait(timeout=0.02)
        except subprocess.TimeoutExpired:
            continue
        pytest.fail(f'recorder exited with {code} while waiting for {what}:\n{rec.output()}')
    return value


@pytest.fixture(scope='module')
def rclpy_context() -> Iterator[Any]:
    """An initialised rclpy context of this module's own (a ``graph`` test uses it)."""
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx)
    try:
        yield ctx
    finally:
        ctx.try_shutdown()
