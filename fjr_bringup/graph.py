"""``fjr run``: the scenario as a ROS 2 node graph (launch is not available, so we start it).

Starts the recorder, one voltage controller per joint, the trajectory node and the plant as
separate processes, or, with ``--composed``, the controller manager (``fjr_manager``: the
loop, the hardware -- fjr/SimPlant by default -- and the controllers in one process; in
lockstep the recorder and the trajectory node join it on its executor), waits until the
run's duration is simulated, stops every process cleanly, checks exit codes and reports on
the recorded bag.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
import json
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time
from typing import IO, Any, NamedTuple, Sequence

from fjr_bringup.rosenv import lease_domain, ros_env
from fjr_manager.node_params_gen import ManagerNodeParams
from fjr_msgs_py.contract import controller_node_name
from fjr_msgs_py.controller_params_gen import ControllerNodeParams
from fjr_msgs_py.convert import period_ns
from fjr_msgs_py.errors import FjrError
from fjr_msgs_py.exit_codes import ExitCode
from fjr_msgs_py.guard_gen import GuardParams
from fjr_msgs_py.guard_params import GUARD_SPECS
from fjr_record.recorder_params_gen import RecorderNodeParams
from fjr_robot.node_params_gen import PlantNodeParams
from fjr_rt.thresholds import THRESHOLDS_PREFIX
from fjr_sim.scenario import Scenario, load_scenario, node_params, write_params_file
from fjr_sim.simulate import run_info, steps_for

#: The controller manager's node name (and process name in ``fjr run --composed``).
MANAGER = 'controller_manager'

#: The module each process of the graph is started with (``python -m LAUNCH MODULE ARGS``).
LAUNCH = 'fjr_ros.launch'
#: ``fjr run --composed`` in lockstep: the manager's /clock every this many samples.
LOCKSTEP_CLOCK_EVERY_N = 10
#: Wall seconds allowed for start-up (discovery, imports, numba cache load).
STARTUP_ALLOWANCE_S = 60.0
#: Wall seconds per simulated second allowed before the bringup gives up (lockstep).
WALL_PER_SIM_S = 300.0
#: Wall seconds between checks of the other processes while waiting for one to exit.
OTHERS_POLL_S = 0.2
#: Wall seconds to wait for a process to exit after SIGINT before SIGKILL.
STOP_GRACE_S = 15.0
#: Exit codes of any node that end the run at once (what the failure says about them): a
#: foreign publisher, a recorder that cannot write its bag (nothing would be recorded).
STOPS_THE_RUN = {
    ExitCode.FOREIGN_PUBLISHER: ' (foreign publisher)',
    ExitCode.RECORD_FAILED: ' (the recorder cannot write the bag)',
}
#: Wall seconds to wait for the recorder, stopped last: it may work through a backlog
#: (fjr_record.recording.BACKLOG_MAX_S) before it closes the bag.
STOP_GRACE_RECORDER_S = 60.0
#: linux/prctl.h
PR_SET_PDEATHSIG = 1


#: The nodes' parameter names, by attribute (the params file this module writes).
_P = PlantNodeParams.names()
_C = ControllerNodeParams.names()
_R = RecorderNodeParams.names()
_M = ManagerNodeParams.names()
_G = GuardParams.names()


def _names(*pairs: Any) -> dict[str, Any]:
    """``{str(name): value}`` of ``name, value, name, value, ...`` (names from ``names()``)."""
    return {str(k): v for k, v in zip(pairs[::2], pairs[1::2])}


class _Terminated(Exception):
    """SIGTERM received by the bringup: stop the graph like on Ctrl-C."""


def _on_sigterm(signum: int, frame: object) -> None:
    raise _Terminated()


@dataclass
class NodeProcess:
    """One child process of the graph."""

    name: str
    argv: list[str]
    log_path: Path
    proc: subprocess.Popen[bytes] | None = None
    log: IO[bytes] | None = None
    returncode: int | None = None
    tee: threading.Thread | None = None
    #: SCHED_FIFO priority the process starts with (0: normal scheduling).
    priority: int = 0
    #: Nice value the process starts with at normal scheduling (0: unchanged).
    nice: int = 0
    #: Environment variables of this process only (over the graph's).
    env: dict[str, str] = field(default_factory=dict)


class NodeLaunch(NamedTuple):
    """One node to start: ``python -m module`` named ``name`` with ``ros_args``."""

    module: str
    name: str
    ros_args: list[str]


@dataclass
class GraphPlan:
    """What to start: module, node name and ROS arguments of each node."""

    nodes: list[NodeLaunch] = field(default_factory=list)
    expect_self_exit: tuple[str, ...] = ('plant', 'recorder')


def plan_graph(
    scenario: Scenario,
    out_dir: Path,
    duration: float,
    realtime: bool,
    composed: bool = False,
    manager_params: dict[str, object] | None = None,
) -> GraphPlan:
    """Node modules and ``--ros-args`` for the scenario (params file written to ``out_dir``).

    ``composed``: the controller manager instead of the plant and the controller processes;
    ``manager_params`` are its parameters (``hardware.plugin``, ``hardware.params.*``,
    ``thresholds.*`` ...). With fjr/SimPlant (the default) the plant's model parameters
    become its ``hardware.params.*``. Without ``composed`` only ``thresholds.*`` may be
    given: the plant node owns the loop then, and judges its statistics with them.
    """
    check_manager_params(composed, manager_params)
    names = scenario.joint_names
    eps = scenario.control_period
    n_steps = steps_for(duration, eps)
    info_file = out_dir / 'run_info.json'
    info = run_info(scenario, 'realtime' if realtime else 'lockstep', duration)
    info_file.write_text(json.dumps(info, sort_keys=True))
    mode = 'realtime' if realtime else 'lockstep'
    n = len(names)
    # Per-node settings go into the generated params file itself: a node-specific entry
    # there would take precedence over a `-p` on the command line. No node uses simulated
    # time: every computation runs on sample stamps, and /clock is for outside tools.
    params = copy.deepcopy(scenario.node_params_for_graph())
    # The recorder follows the graph's foreign-publisher settings (as the plant has them).
    plant_p = node_params(scenario.params, 'plant')
    guard = {s.name: plant_p[s.name] for s in GUARD_SPECS if s.name in plant_p}
    params['recorder'] = {
        **guard,
        **params.get('recorder', {}),
        **_names(
            _R.bag_path,
            str(out_dir / 'bag'),
            _R.joint_names,
            list(names),
            _R.run_info_file,
            str(info_file),
            _R.stop_after_stamp_ns,
            0 if realtime else n_steps * period_ns(eps),
        ),
    }
    every = [scenario.controller_node(j).controller_state_every_n for j in names]
    if not realtime and all(every):
        # the last decimated controller state of each joint, the earliest of them
        params['recorder'][str(_R.controller_state_stop_stamp_ns)] = min(
            n_steps // e * e for e in every
        ) * period_ns(eps)
    for j in names:
        params.setdefault(controller_node_name(j), {}).update(
            _names(_C.joint, j, _C.mode, mode, _C.min_command_subscribers, 2)
        )
    params.setdefault('trajectory', {}).update(mode=mode)
    plant = params.setdefault('plant', {})
    plant.update(_names(_P.mode, mode, _P.duration_s, float(duration)))
    # /joint_states has the recorder and the n controllers as subscribers (composed: the
    # controllers get the samples in memory) and in real time the trajectory node, until
    # the first sample; a user who attaches a tool of their own may raise this with --set.
    plant.setdefault(
        str(_P.lockstep.min_subscribers), (0 if composed else n) + (2 if realtime else 1)
    )
    if not composed and manager_params:
        # Six processes: the plant node owns the real-time loop, so the thresholds on its
        # statistics are the plant's (the same declarations: fjr_rt.thresholds).
        plant.update(manager_params)
    driver = composed and _driver_hardware(dict(manager_params or {}))
    if composed:
        _plan_manager(params, names, mode, duration, realtime, dict(manager_params or {}))
    if driver:
        _plan_driver(params, realtime, duration)
    params_file = write_params_file(params, out_dir / 'params.yaml')

    def ros_args(node: str) -> list[str]:
        return ['--ros-args', '--params-file', str(params_file), '-r', f'__node:={node}']

    plan = GraphPlan()
    plan.nodes.append(NodeLaunch('fjr_record.recorder', 'recorder', ros_args('recorder')))
    if composed:  # no __node remap: it would rename the hosted controllers too
        plan.nodes.append(
            NodeLaunch(
                'fjr_manager.node', MANAGER, ['--ros-args', '--params-file', str(params_file)]
            )
        )
        plan.nodes.insert(
            1, NodeLaunch('fjr_controller.trajectory_node', 'trajectory', ros_args('trajectory'))
        )
        plan.expect_self_exit = (MANAGER,) if realtime else (MANAGER, 'recorder')
        if driver:  # the robot's driver: fjr's plant node, in a process of its own
            plan.nodes.append(NodeLaunch('fjr_plant.node', 'plant', ros_args('plant')))
            if not realtime:
                plan.expect_self_exit = (MANAGER, 'plant', 'recorder')
        return plan
    for j in names:
        node = controller_node_name(j)
        plan.nodes.append(NodeLaunch('fjr_controller.node', node, ros_args(node)))
    plan.nodes.append(
        NodeLaunch('fjr_controller.trajectory_node', 'trajectory', ros_args('trajectory'))
    )
    plan.nodes.append(NodeLaunch('fjr_plant.node', 'plant', ros_args('plant')))
    if realtime:
        plan.expect_self_exit = ('plant',)
    return plan


def check_manager_params(composed: bool, manager_params: dict[str, object] | None) -> None:
    """Without ``composed`` only ``thresholds.*`` may be given (to the plant node).

    With ``composed`` and a driver hardware (fjr/TopicBridge), the driver is fjr's plant
    node, which reads the per-joint commands only: a combined command topic is refused.

    Raises
    ------
    FjrError
        Naming the controller-manager parameters given to a graph without the manager, or
        the combined command topic the plant node cannot read.
    """
    if composed:
        from fjr_hardware.topic_bridge_gen import TopicBridgeParams
        from fjr_manager.node_params import HARDWARE_PARAMS_PREFIX

        key = f'{HARDWARE_PARAMS_PREFIX}.{TopicBridgeParams.names().joint_commands_topic}'
        topic = (manager_params or {}).get(key)
        if topic and _driver_hardware(dict(manager_params or {})):
            raise FjrError(
                f"{key}={topic}: fjr run starts fjr's plant node as the driver, and it reads "
                'the per-joint /<joint>/voltage_command topics only; leave '
                f'{key} unset, or start your own driver (examples/hardware_driver.py '
                f'--joint-commands-topic {topic}) with a controller manager and trajectory '
                'node started by hand (docs/contract.md § 11)'
            )
        return
    other = sorted(k for k in manager_params or {} if not k.startswith(THRESHOLDS_PREFIX))
    if other:
        raise FjrError(
            f'{", ".join(other)}: controller-manager parameters (--hardware, --manager-set) '
            f'need --composed (without it only {THRESHOLDS_PREFIX}* apply, to the plant node)'
        )


def manager_params_of(hardware: str | None, sets: Sequence[str]) -> dict[str, object]:
    """The controller manager's parameters of ``fjr run --hardware P --manager-set N=V``.

    Raises
    ------
    FjrError
        A parameter the manager does not declare (``hardware.params.*`` are passed through).
    """
    from fjr_manager.node_params import HARDWARE_PARAMS_PREFIX, MANAGER_SPECS
    from fjr_sim.scenario import parse_set

    out: dict[str, object] = {} if hardware is None else {str(_M.hardware.plugin): hardware}
    known = {s.name for s in MANAGER_SPECS}
    for item in sets:
        node, name, value = parse_set(item)
        if node not in (None, MANAGER) or not (
            name in known or name.startswith(HARDWARE_PARAMS_PREFIX + '.')
        ):
            raise FjrError(
                f'--manager-set {item!r}: the controller manager has no parameter '
                f'{name!r} (see docs/manager.md)'
            )
        out[name] = value
    return out


def _plan_manager(
    params: dict,
    names: Sequence[str],
    mode: str,
    duration: float,
    realtime: bool,
    manager: dict[str, object],
) -> None:
    """The controller manager's section of the params file (see :func:`plan_graph`)."""
    from fjr_hardware.loader import DEFAULT_PLUGIN
    from fjr_plant.hardware import SIM_PLANT_PARAMETERS

    cm = params.setdefault(MANAGER, {})
    cm.update(
        _names(
            _M.mode,
            mode,
            _M.duration_s,
            float(duration),
            _M.joint_names,
            list(names),
            _M.lockstep.min_subscribers,
            2 if realtime else 1,
            _M.lockstep.min_command_subscribers,
            1,
        )
    )
    if not realtime:  # /clock for the trajectory node in the process (docs/manager.md)
        cm[str(_M.lockstep.clock_every_n)] = LOCKSTEP_CLOCK_EVERY_N
    if manager.get(str(_M.hardware.plugin), '') in ('', DEFAULT_PLUGIN):
        cm.update(
            {
                f'hardware.params.{k}': copy.deepcopy(v)
                for k, v in node_params(params, 'plant').items()
                if k in SIM_PLANT_PARAMETERS
            }
        )
    cm.update(copy.deepcopy(manager))
    for node in ('recorder', 'trajectory'):  # /joint_states and /clock come from the manager
        params.setdefault(node, {}).setdefault(str(_G.expected_publishers.states), MANAGER)


def _driver_hardware(manager: dict[str, object]) -> bool:
    """Whether the manager's hardware is an external driver on the topic contract.

    (``publishes_states``: ``fjr/TopicBridge``, or a class of the same kind); an unknown
    plugin is not: the manager refuses it with its own message.
    """
    from fjr_hardware.loader import HardwareConfigError, resolve

    plugin = str(manager.get(str(_M.hardware.plugin), '') or '')
    if not plugin:
        return False
    try:
        return bool(getattr(resolve(plugin), 'publishes_states', False))
    except HardwareConfigError:
        return False


#: ``fjr run --composed --hardware fjr/TopicBridge``: the bridge's node (the commands'
#: publisher) and the driver's.
BRIDGE_NODE, DRIVER_NODE = 'topic_bridge', 'plant'


def _plan_driver(params: dict, realtime: bool, duration: float) -> None:
    """The plant node as the external driver of ``fjr/TopicBridge`` (:func:`plan_graph`).

    It publishes ``/joint_states`` (and ``/clock``), the bridge the commands, the hosted
    controllers their states; the recorder and the trajectory node take the samples from
    the driver, the driver and the recorder the commands from the bridge (the hosted
    controllers' command publishers, which never publish then, stay allowed).
    """
    from fjr_hardware.topic_bridge_gen import TopicBridgeParams
    from fjr_manager.node_params import HARDWARE_PARAMS_PREFIX

    commands = f'{BRIDGE_NODE},{{joint}}_controller'
    cm = params[MANAGER]
    bridge = TopicBridgeParams.names()
    cm.setdefault(f'{HARDWARE_PARAMS_PREFIX}.{bridge.driver_node}', DRIVER_NODE)
    cm.setdefault(f'{HARDWARE_PARAMS_PREFIX}.{bridge.node_name}', BRIDGE_NODE)
    plant = params['plant']
    plant[str(_G.expected_publishers.commands)] = commands
    # /joint_states: the recorder and the bridge (and the trajectory node until the first
    # sample, in real time)
    plant[str(_P.lockstep.min_subscribers)] = 3 if realtime else 2
    if realtime:
        # No end of its own: the manager's run starts at the first sample it reads, after
        # its controllers are configured (seconds after the driver's sample 0 on a loaded
        # machine), so a driver with a duration fell silent before the manager was done
        # (exit 7). The graph stops it once the manager has finished (run_graph).
        plant[str(_P.duration_s)] = 0.0
    for node in ('recorder', 'trajectory'):
        params[node][str(_G.expected_publishers.states)] = DRIVER_NODE
    params['recorder'][str(_G.expected_publishers.commands)] = commands


def _realtime_companions(procs: Sequence[NodeProcess], manager: dict[str, object]) -> None:
    """Real time, composed: the companions' SCHED_FIFO, the manager's publication mode.

    The trajectory node below the manager's other threads, the recorder at normal scheduling
    with a lower nice value, an external driver above them; the manager
    publishes asynchronously unless its hardware publishes the commands
    (:mod:`fjr_rt.process`, docs/manager.md).
    """
    from fjr_hardware.loader import resolve
    from fjr_rt.process import companion_nice, companion_priority, publication_env

    key = str(_M.realtime.other_threads_priority)
    other = manager.get(key, ManagerNodeParams.spec(key).default)
    loop = manager.get(str(_M.realtime.priority), 1)
    for p in procs:
        p.priority = companion_priority(p.name, int(str(other)) if loop else 0)
        p.nice = companion_nice(p.name, int(str(other)) if loop else 0)
        if p.name == MANAGER:
            plugin = str(manager.get(str(_M.hardware.plugin), '') or 'fjr/SimPlant')
            try:
                commands = getattr(resolve(plugin), 'publishes_commands', False)
            except ValueError:
                commands = False  # the manager says what is wrong with the plugin
            p.env = publication_env(commands)


def _die_with_parent() -> None:
    """In the child: get SIGINT when the bringup dies, however it dies (Linux prctl)."""
    try:
        import ctypes

        libc = ctypes.CDLL('libc.so.6', use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGINT)
    except OSError:
        pass


def _start(np_: NodeProcess, env: dict[str, str], echo: bool) -> None:
    np_.log = open(np_.log_path, 'wb')  # noqa: SIM115 - closed in _close
    preexec = _die_with_parent
    if np_.priority > 0:
        from fjr_rt.process import describe_policy, off_loop_cpus, process_realtime

        cpus = off_loop_cpus()

        def preexec() -> None:
            _die_with_parent()
            process_realtime(np_.priority, cpus)

    elif np_.nice:
        from fjr_rt.process import describe_nice, process_nice

        def preexec() -> None:
            _die_with_parent()
            process_nice(np_.nice)

    np_.proc = subprocess.Popen(
        np_.argv,
        env={**env, **np_.env},
        stdin=subprocess.DEVNULL,
        stdout=np_.log,
        stderr=subprocess.PIPE if echo else subprocess.STDOUT,
        preexec_fn=preexec,
    )
    if np_.priority > 0:
        from fjr_rt.watchdog import ensure_watchdog

        said = f'{describe_policy(np_.proc.pid)}; {ensure_watchdog(np_.proc.pid)}'
        print(f'{np_.name}: {said}', file=sys.stderr, flush=True)
    elif np_.nice:
        print(f'{np_.name}: {describe_nice(np_.proc.pid)}', file=sys.stderr, flush=True)
    if echo:  # the node's log lines go to the log file and to our stderr
        np_.tee = threading.Thread(target=_tee, args=(np_.proc.stderr, np_.log), daemon=True)
        np_.tee.start()


def _tee(src: IO[bytes], log: IO[bytes]) -> None:
    for line in iter(src.readline, b''):
        log.write(line)
        log.flush()
        sys.stderr.buffer.write(line)
        sys.stderr.buffer.flush()
    src.close()


def _close(np_: NodeProcess) -> None:
    if np_.tee is not None:
        np_.tee.join(timeout=5.0)
        np_.tee = None
    if np_.log is not None:
        np_.log.close()
        np_.log = None


def _wait(
    np_: NodeProcess, deadline: float, others: Sequence[NodeProcess] = ()
) -> tuple[str, int | None]:
    """Wait for ``np_`` to exit: ``(its name, its code)``, or the code None at the deadline.

    One of ``others`` exiting with a code of :data:`STOPS_THE_RUN` (a foreign publisher,
    a recorder that cannot write) ends the wait early: the name and
    code are then that process's. Any other exit of theirs is left to the plant to handle
    (lockstep: its command timeout; real time: 0 V, and a restarted controller resumes).
    """
    assert np_.proc is not None
    while True:
        try:
            np_.returncode = np_.proc.wait(
                timeout=min(OTHERS_POLL_S, max(0.0, deadline - time.monotonic()))
            )
            return np_.name, np_.returncode
        except subprocess.TimeoutExpired:
            pass
        for q in others:
            if q.proc is not None and q.proc.poll() in STOPS_THE_RUN:
                q.returncode = q.proc.returncode
                return q.name, q.returncode
        if time.monotonic() >= deadline:
            return np_.name, None


def _stop_all(group: Sequence[NodeProcess], grace_s: float = STOP_GRACE_S) -> None:
    """SIGINT every process of ``group`` at once, then wait for each (SIGKILL after grace)."""
    running = [q for q in group if q.proc is not None and q.proc.poll() is None]
    for q in group:
        if q.proc is not None and q not in running:
            q.returncode = q.proc.returncode
    for q in running:
        assert q.proc is not None
        q.proc.send_signal(signal.SIGINT)
    deadline = time.monotonic() + grace_s
    for q in running:
        assert q.proc is not None
        try:
            q.returncode = q.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            q.proc.kill()
            q.returncode = q.proc.wait()


def stop_graph(procs: Sequence[NodeProcess]) -> None:
    """Stop the graph along its data flow: every publishing node together, the recorder last.

    Plant, controllers and trajectory node (or the composed process) get SIGINT at once --
    none answers or publishes anything new from then on -- and each exits once its
    subscribers acknowledged what it published (:func:`fjr_ros.spin.flush_publishers`);
    then the recorder, which drains what is still queued: the bag holds everything the graph
    published up to the stop. (Stopping the recorder first lost what was still in flight
    to it: on a loaded machine, hundreds of samples or commands. Stopping the plant alone
    first would let the controllers answer a spoofing publisher's samples meanwhile.)
    """
    recorders = [p for p in procs if p.name == 'recorder']
    # With no recorder process of its own (composed lockstep), the recorder lives in the
    # composed process: that one closes the bag, and gets the recorder's grace to do it.
    _stop_all(
        [p for p in procs if p.name != 'recorder'],
        STOP_GRACE_S if recorders else STOP_GRACE_RECORDER_S,
    )
    _stop_all(recorders, STOP_GRACE_RECORDER_S)


def _tail(path: Path, lines: int = 15) -> str:
    try:
        return '\n'.join(path.read_text(errors='replace').splitlines()[-lines:])
    except OSError:
        return ''


@dataclass(frozen=True)
class GraphResult:
    """Outcome of a graph run."""

    out_dir: Path
    bag: Path
    wall_s: float
    returncodes: dict[str, int | None]
    domain_id: int


def run_graph(
    scenario: Scenario,
    out_dir: Path,
    duration: float | None = None,
    realtime: bool = False,
    composed: bool = False,
    domain_id: int | None = None,
    network: bool = False,
    echo_plant: bool = True,
    manager_params: dict[str, object] | None = None,
) -> GraphResult:
    """Run the node graph of ``scenario`` into ``out_dir``; raise FjrError on any fault.

    ``composed``: the controller manager with ``manager_params`` (:func:`plan_graph`).
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and any(out_dir.iterdir()):
        raise FjrError(f'{out_dir} exists and is not empty; choose a new --out')
    (out_dir / 'logs').mkdir(parents=True, exist_ok=True)
    duration = scenario.duration if duration is None else float(duration)
    plan = plan_graph(scenario, out_dir, duration, realtime, composed, manager_params)
    lease = lease_domain(domain_id)
    env = ros_env(lease.domain_id, network)
    py = sys.executable
    # Each node module's main() through fjr_ros.launch: no interpreter teardown at the end.
    procs = [
        NodeProcess(
            n.name, [py, '-m', LAUNCH, n.module, *n.ros_args], out_dir / 'logs' / f'{n.name}.log'
        )
        for n in plan.nodes
    ]
    self_exit = list(plan.expect_self_exit)
    if composed and realtime:
        _realtime_companions(procs, dict(manager_params or {}))
    if composed and not realtime:
        # Lockstep: the recorder and the trajectory node join the controller manager's
        # process and executor, which paces the loop to what the recorder takes. Real time:
        # they keep processes of their own, off the control loop's CPU, and the manager runs
        # as `ros2 run fjr controller_manager` does.
        # An external driver (fjr/TopicBridge) keeps a process of its own.
        spec = out_dir / 'composed.json'
        spec.write_text(json.dumps([list(n) for n in plan.nodes if n.name != DRIVER_NODE]))
        drivers = [p for p in procs if p.name == DRIVER_NODE]
        procs = [
            NodeProcess(
                MANAGER,
                [py, '-m', LAUNCH, 'fjr_bringup.composed', str(spec)],
                out_dir / 'logs' / f'{MANAGER}.log',
            ),
            *drivers,
        ]
        # Real time: the driver runs until the manager finished, then it is stopped.
        self_exit = [MANAGER, *(p.name for p in drivers if not realtime)]
    by_name = {p.name: p for p in procs}
    t0 = time.monotonic()
    deadline = (
        t0 + STARTUP_ALLOWANCE_S + WALL_PER_SIM_S * duration + (duration if realtime else 0.0)
    )
    failed: list[str] = []
    main_thread = threading.current_thread() is threading.main_thread()
    # SIGINT and SIGTERM stop the graph cleanly, also where this process inherited SIGINT
    # ignored (a background job of a non-interactive shell starts with SIGINT ignored).
    previous = (
        (
            signal.signal(signal.SIGTERM, _on_sigterm),
            signal.signal(signal.SIGINT, signal.default_int_handler),
        )
        if main_thread
        else None
    )
    try:
        for p in procs:
            _start(p, env, echo=echo_plant and p.name in ('plant', MANAGER))
        for name in self_exit:
            p = by_name[name]
            who, code = _wait(p, deadline, [q for q in procs if q is not p])
            if code is None:
                failed.append(f'{name} did not finish in time')
                break
            if code != 0:
                failed.append(f'{who} exited with code {code}' + STOPS_THE_RUN.get(code, ''))
                break
            if name in ('plant', MANAGER) and realtime and 'recorder' in by_name:
                stop_graph(procs)  # the recorder last: it drains what is in flight
    except (KeyboardInterrupt, _Terminated):
        failed.append('interrupted; the graph was stopped and the bag closed')
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous[0])
            signal.signal(signal.SIGINT, previous[1])
        stop_graph(procs)
        for p in procs:
            _close(p)
        lease.release()
    wall = time.monotonic() - t0
    codes = {p.name: p.returncode for p in procs}
    for p in procs:
        if p.returncode not in (0, None) and not any(p.name in f for f in failed):
            failed.append(f'{p.name} exited with code {p.returncode}')
    if failed:
        details = '\n'.join(
            f'--- {p.name} (last lines of {p.log_path}):\n{_tail(p.log_path)}'
            for p in procs
            if p.returncode != 0
        )
        raise FjrError('node graph failed: ' + '; '.join(failed) + '\n' + details)
    return GraphResult(out_dir, out_dir / 'bag', wall, codes, lease.domain_id)


def default_graph_out(name: str) -> Path:
    """``runs/<name>-graph-<time>``: where a graph run goes without ``--out``."""
    return Path('runs') / f'{name}-graph-{time.strftime("%Y%m%d-%H%M%S")}'


def _import_report_modules() -> None:
    """Import the bag reader, the metrics and the report (``run_and_report``'s thread)."""
    import fjr_bag.bag_read  # noqa: F401 - imported for later use
    import fjr_report.report  # noqa: F401
    import fjr_sim.metrics  # noqa: F401


def run_and_report(
    scenario_id: str,
    *,
    sets: Sequence[str] = (),
    robot: str | None = None,
    duration: float | None = None,
    out: Path | None = None,
    realtime: bool = False,
    composed: bool = False,
    domain_id: int | None = None,
    network: bool = False,
    quiet: bool = False,
    report_dir: Path | None = None,
    manager_params: dict[str, object] | None = None,
    read_back: bool = True,
) -> int:
    """``fjr run`` / ``fjr demo``: run the graph, print the metrics tables, optionally report.

    ``out``: the run directory (default :func:`default_graph_out`); ``report_dir``: also write
    the HTML/PNG report there; ``read_back=False``: the bag only, no metrics (a long run's
    bag is read later by ``fjr report``). Returns the exit code.
    """
    scenario = load_scenario(scenario_id, sets, robot)
    if scenario.sweep() is not None:
        raise FjrError(
            f'{scenario.name} declares a sweep; run each value with --set, e.g. '
            f'--set control_period_s=0.005'
        )
    out = Path(out) if out else default_graph_out(scenario.name)
    duration = scenario.duration if duration is None else duration
    mode = 'real time' if realtime else 'lockstep (simulated time)'
    print(
        f'fjr run {scenario.name}: {duration:g} s, {mode}, '
        f'{"controller manager" if composed else "separate processes"} -> {out}',
        flush=True,
    )
    check_manager_params(composed, manager_params)  # before the run directory is made
    # What reads the bag back and reports is imported while the graph runs (this process
    # only waits meanwhile), not before the graph starts; not at all without a read-back.
    if read_back:
        threading.Thread(target=_import_report_modules, daemon=True).start()
    res = run_graph(
        scenario,
        out,
        duration,
        realtime=realtime,
        composed=composed,
        domain_id=domain_id,
        network=network,
        echo_plant=not quiet,
        manager_params=manager_params,
    )
    if not read_back:
        print(
            f'{duration:g} s simulated in {res.wall_s:.1f} s wall; exit codes '
            f'{res.returncodes}; bag {res.bag} (not read back: fjr report {res.bag})'
        )
        return 0
    from fjr_bag.bag_read import read_run
    from fjr_report.report import rows_report
    from fjr_sim.metrics import run_metrics

    metrics = run_metrics(read_run(res.bag))  # the bag is read once, for both
    rows = [{**metrics, 'bag': str(res.bag)}]  # what report_text([res.bag]) computes
    metrics.update(
        wall_s=res.wall_s, real_time_factor=duration / res.wall_s, domain_id=res.domain_id
    )
    (out / 'metrics.json').write_text(json.dumps(metrics, indent=2, sort_keys=True))
    print(
        f'{duration:g} s simulated in {res.wall_s:.1f} s wall (real-time factor '
        f'{duration / res.wall_s:.2f}); exit codes {res.returncodes}; bag {res.bag}'
    )
    text, rows, _ = rows_report(rows)
    print(text)
    before = metrics.get('samples_before_first_command', 0)
    after = metrics.get('samples_after_last_command', 0)
    if before or after:
        print(
            f'metrics over the commanded span: the {before} samples before the first '
            f'command and the {after} after the last (the driver, its motors at 0 V) '
            'are in the bag, not in the metrics'
        )
    if report_dir is not None:
        from fjr_report.run_report import write_report

        print(f'report: {write_report(Path(report_dir), [res.bag], text, rows)}')
    return 0
