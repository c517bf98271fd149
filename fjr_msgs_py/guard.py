"""Only the graph may publish what a node consumes: expected publishers, checked on the graph.

DDS security (SROS2) is not available in the PyPI wheels, and rclpy does not tell a callback
which publisher sent a message, so a node protects itself with what ROS 2 does offer: it
knows which node may publish each topic it consumes (the plant for states and ``/clock``,
``<joint>_controller`` for a joint's commands, ``trajectory`` for the reference; overridable,
e.g. for a hardware driver of another name) and checks the ROS graph
(``Node.get_publishers_info_by_topic``) on a steady timer. A publisher of any other node
is a **foreign publisher**: the node reports it (ERROR on
``/diagnostics`` naming the node and the topic, and in its log) and, with
``foreign_publishers = stop`` (the default), ends the run with exit code
``ExitCode.FOREIGN_PUBLISHER``; with ``warn`` it goes on.

For a message at hand, :meth:`PublisherGuard.clean` answers whether only expected
publishers are matched on its topic (``Subscription.get_publisher_count``, one cheap call,
and the graph's names of the topic's publishers whenever that count changes): a message can
only come from a matched publisher, so while only expected ones are matched the message is
the graph's own. The recorder uses it to keep foreign data out of the bag.

What this does not protect against (docs/safety.md's threat model): a process that names its
node like the expected one *and* replaces it, or one that only subscribes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

from fjr_msgs_py.guard_gen import GuardParams

#: Values of the ``foreign_publishers`` parameter.
FOREIGN_POLICIES: tuple[str, ...] = ('stop', 'warn')
#: How long [s] a stopping node waits for its ERROR report to be acknowledged (recorded).
FINAL_REPORT_ACK_S = 5.0
#: The name rmw gives an endpoint whose node is not discovered yet.
UNKNOWN_NODE_NAME = '_NODE_NAME_UNKNOWN_'


@dataclass(frozen=True)
class ForeignPublisher:
    """A publisher on a consumed topic that the graph does not expect."""

    topic: str
    node: str
    reason: str

    def __str__(self) -> str:
        return f'{self.topic} <- {self.node} ({self.reason})'


def _fq(namespace: str, name: str) -> str:
    ns = namespace.rstrip('/')
    return f'{ns}/{name}' if name else ns


def _matches(allowed: str, namespace: str, name: str) -> bool:
    """``allowed`` is a node name (any namespace) or a fully qualified ``/ns/name``."""
    if allowed.startswith('/'):
        return _fq(namespace, name) == allowed
    return name == allowed


#: The guard parameters' names, by attribute.
_N = GuardParams.names()
#: Key of the foreign publishers found in a node's ERROR diagnostics (the parameter's name).
FOREIGN_KEY = str(_N.foreign_publishers)


def check_policy(value: str) -> str:
    """The ``foreign_publishers`` value, or ValueError naming the choices."""
    if value not in FOREIGN_POLICIES:
        raise ValueError(
            f'{_N.foreign_publishers}: must be one of {", ".join(FOREIGN_POLICIES)}, got {value!r}'
        )
    return value


def expected_from_params(
    p: GuardParams, joint_names: Sequence[str], topics: Mapping[str, str]
) -> dict[str, list[str]]:
    """Topic -> allowed publisher names, from the ``expected_publishers.*`` parameters.

    ``topics`` maps each consumed topic to its role: ``states``, ``reference`` or
    ``command:<joint>``.
    """
    out: dict[str, list[str]] = {}

    def names(value: str) -> list[str]:  # one name, or several separated by commas
        return [n.strip() for n in str(value).split(',') if n.strip()]

    e = p.expected_publishers

    for topic, role in topics.items():
        if role == 'states':
            out[topic] = names(e.states)
        elif role == 'reference':
            out[topic] = names(e.reference)
        elif role.startswith('command:'):
            joint = role.split(':', 1)[1]
            out[topic] = [n.replace('{joint}', joint) for n in names(e.commands)]
        else:
            raise ValueError(f'unknown publisher role {role!r} for {topic}')
    return out


class PublisherGuard:
    """The expected publishers of a node's consumed topics, checked against the ROS graph.

    Parameters
    ----------
    node : rclpy.node.Node
    expected : mapping of str to sequence of str
        Topic -> the node names that may publish it (one publisher each).
    """

    def __init__(self, node: Any, expected: Mapping[str, Sequence[str]]) -> None:
        self.node = node
        self.expected = {t: list(names) for t, names in expected.items()}
        self._seen: set[tuple[str, str, bytes]] = set()
        self._previous: set[tuple[str, str, bytes]] = set()
        self.foreign: list[ForeignPublisher] = []
        #: Topic -> the matched publisher count last found to be only expected publishers.
        self._vetted: dict[str, int] = {}

    def scan(self) -> list[ForeignPublisher]:
        """Every foreign publisher on the graph now."""
        found = []
        for topic, allowed in self.expected.items():
            for info in self.node.get_publishers_info_by_topic(topic):
                ns, name = info.node_namespace, info.node_name
                if name == UNKNOWN_NODE_NAME:  # discovered, its node not yet: next check
                    continue
                # Several publishers of an expected name are not a fault: a killed process's
                # endpoints stay in the graph until its DDS lease ends, next to those of its
                # restarted successor (and a name cannot prove identity anyway).
                if not any(_matches(a, ns, name) for a in allowed):
                    found.append(
                        ForeignPublisher(topic, _fq(ns, name), f'expected {" or ".join(allowed)}')
                    )
        return found

    def check(self) -> list[ForeignPublisher]:
        """Foreign publishers not reported before, each once.

        A publisher counts once two consecutive checks found it: an endpoint of a process
        that just ended can linger in the graph for a moment, and is not a fault.
        """
        new = []
        now = set()
        for fp in self.scan():
            key = (fp.topic, fp.node, fp.reason.encode())
            now.add(key)
            if key in self._seen or key not in self._previous:
                continue
            self._seen.add(key)
            self.foreign.append(fp)
            new.append(fp)
        self._previous = now
        return new

    def clean(self, topic: str, subscription: Any) -> bool:
        """Whether only expected publishers are matched on ``topic`` right now.

        No more publishers matched than expected (one cheap call per message), and, each time
        that count changes, none of the graph's publishers of ``topic`` named otherwise: a
        foreign publisher matched before the expected one (a flood started before the run)
        has the expected count on its own. An endpoint whose node is not discovered yet
        does not decide: True, as by the count, and looked up again at the next message (a
        message of the graph's own is never held back or lost for a discovery race).
        """
        allowed = self.expected.get(topic)
        if allowed is None:
            return True
        n = subscription.get_publisher_count()
        if n > len(allowed):
            return False
        if self._vetted.get(topic) == n:
            return True
        infos = self.node.get_publishers_info_by_topic(topic)
        if any(i.node_name == UNKNOWN_NODE_NAME for i in infos):
            return True
        if any(
            not any(_matches(a, i.node_namespace, i.node_name) for a in allowed) for i in infos
        ):
            return False
        self._vetted[topic] = n
        return True

    @staticmethod
    def describe(found: Iterable[ForeignPublisher]) -> str:
        """One line naming the foreign publishers."""
        return '; '.join(str(f) for f in found)


def watch(node: Any, guard: PublisherGuard, period_s: float, on_new: Any) -> Any:
    """Check the graph every ``period_s`` [s, steady clock]; ``on_new(found)`` on new ones.

    The first check runs at once, so a foreign publisher present before the node is found
    one period later (two consecutive checks, :meth:`PublisherGuard.check`). Logs each new
    foreign publisher as an error. Returns the timer.
    """
    import rclpy.clock

    def tick() -> None:
        found = guard.check()
        if found:
            node.get_logger().error(f'foreign publisher(s): {guard.describe(found)}')
            on_new(found)

    steady = rclpy.clock.Clock(clock_type=rclpy.clock.ClockType.STEADY_TIME)
    timer = node.create_timer(period_s, tick, clock=steady)
    tick()
    return timer
