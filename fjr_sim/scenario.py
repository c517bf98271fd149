"""Scenarios: ROS 2 params files (``--ros-args --params-file`` format) for sim and graph.

A scenario is a robot followed by one node-name keyed file (``sim1`` … ``sim6``, ``arm6`` in
``config/scenarios/`` or any path). The robot is ``config/robot.yaml`` (``arm6``:
``config/arm6.urdf``) unless ``--robot FILE`` names another: a params file with a ``plant``
block, or a URDF, which becomes the plant's ``robot_description`` with the motor, gear and
spring parameters of its ``<ros2_control>`` block as the ``motor.*`` / ``joint.*`` parameters.
Later files override earlier ones, and a layer that sets ``plant.robot_description`` replaces
the robot of the layers before it (their ``dh.*`` / ``link.*`` are dropped); ``/**`` holds
parameters that every node shares. A file of overrides names the scenario it layers on,
``fjr_scenario: {ros__parameters: {base: sim1}}`` (an id or a file): :func:`resolve_layers`
loads that base before it. ``--set [node:]name=value`` overrides a parameter in every
node block that has it (or only in ``node``).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
import math
import os
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np
import yaml

from fjr_controller.controllers import KIND
from fjr_controller.errors import ControllerParameterError
from fjr_controller.law import VoltageLawParams
from fjr_controller.params import (
    cascade_params_from_ros,
    controller_from_ros,
    controller_node_params,
    law_params_from_ros,
    make_law,
    trajectory_params_from_ros,
)
from fjr_controller.trajectory import TrajectoryParams
from fjr_msgs_py.contract import controller_node_name
from fjr_msgs_py.controller_params import CONTROLLER_SPECS
from fjr_msgs_py.controller_params_gen import ControllerNodeParams, TrajectoryNodeParams
from fjr_msgs_py.trajectory_params import TRAJECTORY_SPECS
from fjr_params.spec import WILDCARD, NodeParams, ParamError, ParamSpec, node_params
from fjr_record.recorder_params import RECORDER_SPECS
from fjr_robot.errors import PlantParameterError
from fjr_robot.from_ros import plant_node_params, plant_params_from_ros, plant_params_of
from fjr_robot.node_params import PLANT_SPECS
from fjr_robot.node_params_gen import PlantNodeParams
from fjr_robot.params import GEOMETRY_PARAMETER_NAMES, PlantParams
from fjr_sim.errors import ScenarioError
from fjr_sim.scenario_names import EXAMPLE_SCENARIOS, SCENARIO_NAMES

SWEEP_NODE = 'fjr_sweep'
#: Not a node either: ``fjr_scenario.base`` names the scenario a params file layers on.
SCENARIO_NODE = 'fjr_scenario'
SCENARIO_PARAMETERS = frozenset({'base'})

#: Names the layers and ``--set`` handle before the typed structs are built.
JOINT_NAMES = PlantNodeParams.name(lambda p: p.joint_names)
ROBOT_DESCRIPTION = PlantNodeParams.name(lambda p: p.robot_description)
CONTROLLER_JOINT = ControllerNodeParams.name(lambda p: p.joint)
_EPS = ControllerNodeParams.name(lambda p: p.control_period_s)
#: The ``cascade.*`` gains a baseline's tuning rule gives.
CASCADE_GAINS = ControllerNodeParams.group_names(ControllerNodeParams.names().cascade)

#: Parameters every rclpy node has.
COMMON_PARAMETERS = frozenset({'use_sim_time'})
SWEEP_PARAMETERS = frozenset({'parameter', 'values'})


def _names(specs: list[ParamSpec]) -> frozenset[str]:
    return frozenset(s.name for s in specs)


def known_parameters(node: str, joint_names: Iterable[str]) -> frozenset[str] | None:
    """Parameter names node ``node`` accepts, or None if the graph has no such node."""
    controllers = {controller_node_name(j) for j in joint_names}
    if node == 'plant':
        names = _names(PLANT_SPECS)
    elif node in controllers:
        names = _names(CONTROLLER_SPECS)
    elif node == 'trajectory':
        names = _names(TRAJECTORY_SPECS)
    elif node == 'recorder':
        names = _names(RECORDER_SPECS)
    elif node == SWEEP_NODE:
        return SWEEP_PARAMETERS
    elif node == WILDCARD:
        names = (
            _names(PLANT_SPECS)
            | _names(CONTROLLER_SPECS)
            | _names(TRAJECTORY_SPECS)
            | _names(RECORDER_SPECS)
        )
    else:
        return None
    return names | COMMON_PARAMETERS


def check_keys(layers: list[tuple[Path, NodeParams]]) -> None:
    """Fail on an unknown node or parameter (naming file and key) or a missing one.

    Raises
    ------
    ScenarioError
        ``<file>: unknown parameter '<node>.<key>'``, ``<file>: unknown node '<node>'``, or
        ``missing parameter '<node>.<key>' (searched: files)``.
    """
    merged = merge(layer for _, layer in layers)
    joints = merged.get('plant', {}).get(JOINT_NAMES) or []
    for path, layer in layers:
        for node, params in layer.items():
            known = known_parameters(node, joints)
            if known is None and node.endswith('_controller'):
                raise ScenarioError(
                    f"{path}: node '{node}' controls no joint of the robot "
                    f'(its joints: {", ".join(joints)}); is the scenario '
                    'written for another robot (--robot)?'
                )
            if known is None:
                raise ScenarioError(
                    f"{path}: unknown node '{node}' (the graph has plant, "
                    'trajectory, recorder, <joint>_controller, /**)'
                )
            for key in params:
                if key not in known:
                    raise ScenarioError(f"{path}: unknown parameter '{node}.{key}'")
    searched = ', '.join(str(p) for p, _ in layers)
    hint = ''
    if len(layers) == 2:  # the robot and one file: perhaps overrides without their base
        hint = (
            f'; a file of overrides names the scenario it layers on: '
            f'{SCENARIO_NODE}: {{ros__parameters: {{base: sim1}}}}'
        )
    required = [('plant', PLANT_SPECS), ('trajectory', TRAJECTORY_SPECS)] + [
        (controller_node_name(j), CONTROLLER_SPECS) for j in joints
    ]
    for node, specs in required:
        eff = node_params(merged, node)
        for spec in specs:
            if (
                spec.default is None
                and not spec.optional
                and spec.name not in eff
                and not (spec.name == CONTROLLER_JOINT and node.endswith('_controller'))
            ):
                raise ScenarioError(
                    f"missing parameter '{node}.{spec.name}' (searched: {searched}){hint}"
                )


def config_dir() -> Path:
    """The directory holding ``robot.yaml`` and ``scenarios/``.

    ``$FJR_CONFIG_DIR`` if set, else the source checkout's ``config/``, else the installed
    ``share/fjr/config`` of a colcon workspace.
    """
    env = os.environ.get('FJR_CONFIG_DIR')
    if env:
        return Path(env)
    here = Path(__file__).resolve().parents[1] / 'config'
    if (here / 'robot.yaml').is_file():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory('fjr')) / 'config'
    except Exception as exc:  # noqa: BLE001 - any failure means: not found
        raise ScenarioError('cannot find fjr config/ (set FJR_CONFIG_DIR)') from exc


def _flatten(d: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f'{prefix}{k}'
        if isinstance(v, Mapping):
            out.update(_flatten(v, key + '.'))
        else:
            out[key] = v
    return out


def _unflatten(flat: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, v in flat.items():
        node = out
        *parents, leaf = key.split('.')
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = v
    return out


#: libyaml's safe loader where PyYAML has it (5x faster, the same documents), else PyYAML's.
_SAFE_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)


def load_params_file(path: Path) -> NodeParams:
    """Read one params file into ``{node_name: {flat.param.name: value}}``.

    Raises
    ------
    ScenarioError
        Naming the file and the offending key when the layout is not that of a ROS 2 params
        file.
    """
    try:
        raw = yaml.load(Path(path).read_text(), Loader=_SAFE_LOADER)
    except OSError as exc:
        raise ScenarioError(f'{path}: cannot read: {exc.strerror}') from exc
    except yaml.YAMLError as exc:
        raise ScenarioError(f'{path}: not valid YAML: {exc}') from exc
    if not isinstance(raw, Mapping):
        raise ScenarioError(f'{path}: expected a mapping of node names to ros__parameters')
    out: NodeParams = {}
    for node, body in raw.items():
        if not isinstance(body, Mapping) or set(body) != {'ros__parameters'}:
            raise ScenarioError(f"{path}: node '{node}' must hold exactly 'ros__parameters'")
        params = body['ros__parameters']
        if not isinstance(params, Mapping):
            raise ScenarioError(f"{path}: '{node}.ros__parameters' must be a mapping")
        out[str(node).lstrip('/') if node != WILDCARD else WILDCARD] = _flatten(params)
    return out


def merge(layers: Iterable[NodeParams]) -> NodeParams:
    """Merge params files, later ones overriding earlier ones per node and parameter.

    A layer whose ``plant`` block sets a ``robot_description`` replaces the robot before it:
    the earlier ``dh.*`` / ``link.*`` parameters are dropped.
    """
    out: NodeParams = {}
    for layer in layers:
        if layer.get('plant', {}).get(ROBOT_DESCRIPTION):
            for name in GEOMETRY_PARAMETER_NAMES:
                out.get('plant', {}).pop(name, None)
        for node, params in layer.items():
            out.setdefault(node, {}).update(copy.deepcopy(params))
    return out


def robot_layer(path: Path) -> NodeParams:
    """A robot file as a params layer: a params file as it is, a URDF (``.urdf``) as plant params.

    A URDF gives the plant's ``robot_description``, ``joint_names`` and its ``<ros2_control>``
    values as the ``motor.*`` / ``joint.*`` parameters.

    Raises
    ------
    ScenarioError
        If the file cannot be read or is not a URDF fjr can model.
    """
    path = Path(path)
    if path.suffix.lower() != '.urdf':
        return load_params_file(path)
    from fjr_robot.urdf import motor_params_from_urdf, read_urdf

    try:
        robot = read_urdf(path)
        plant: dict[str, Any] = {
            ROBOT_DESCRIPTION: robot.text,
            JOINT_NAMES: [j.name for j in robot.chain],
        }
        plant.update(motor_params_from_urdf(robot))
    except PlantParameterError as exc:
        raise ScenarioError(str(exc)) from exc
    return {'plant': plant}


def parse_set(item: str) -> tuple[str | None, str, Any]:
    """Parse ``[node:]name=value`` (value parsed as YAML: numbers, lists, strings)."""
    if '=' not in item:
        raise ScenarioError(f'--set {item!r}: expected [node:]name=value')
    lhs, rhs = item.split('=', 1)
    node, _, name = lhs.rpartition(':')
    if not name:
        raise ScenarioError(f'--set {item!r}: empty parameter name')
    try:
        value = _numbers(yaml.safe_load(rhs))
    except yaml.YAMLError as exc:
        raise ScenarioError(f'--set {item!r}: cannot parse value: {exc}') from exc
    return (node or None), name, value


def _numbers(value: Any) -> Any:
    """YAML 1.1 reads ``1e9`` (no dot) as a string: take such a string as the float it is."""
    if isinstance(value, list):
        return [_numbers(v) for v in value]
    if isinstance(value, str):
        try:
            number = float(value)
        except ValueError:
            return value
        return number if math.isfinite(number) else value
    return value


def _broadcast(value: Any, current: Any, declared_array: bool, joints: list[str]) -> Any:
    """A single number for a per-joint array parameter means that value for every joint."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return value
    if isinstance(current, list):
        return [float(value)] * len(current)
    if declared_array and joints:
        return [float(value)] * len(joints)
    return value


def apply_sets(params: NodeParams, sets: Iterable[str]) -> NodeParams:
    """Apply ``--set`` overrides; an unknown node or parameter is an error."""
    out = copy.deepcopy(params)
    for item in sets:
        node, name, value = parse_set(item)
        if node is not None:
            if node not in out:
                raise ScenarioError(
                    f'--set {item!r}: no node {node!r} in the scenario '
                    f'(nodes: {", ".join(sorted(out))})'
                )
            targets = [node]
        else:
            targets = [n for n, p in out.items() if name in p]
            if not targets:  # set nowhere yet: every node of the graph that declares it
                joints = out.get('plant', {}).get(JOINT_NAMES, [])
                targets = [
                    n
                    for n in out
                    if n not in (WILDCARD, SWEEP_NODE)
                    and name in (known_parameters(n, joints) or ())
                ]
        joints = out.get('plant', {}).get(JOINT_NAMES, [])
        if not targets or not all(_accepts(out, n, name, joints) for n in targets):
            raise ScenarioError(f'--set {item!r}: unknown parameter {name!r}')
        arrays = _array_parameters()
        for n in targets:
            out[n][name] = _broadcast(
                value, node_params(out, n).get(name), name in arrays, list(joints)
            )
    return out


def _array_parameters() -> frozenset[str]:
    """Names of the declared per-joint array parameters (double arrays)."""
    return frozenset(
        s.name
        for s in (*PLANT_SPECS, *CONTROLLER_SPECS, *TRAJECTORY_SPECS)
        if s.type == 'double_array'
    )


def _accepts(params: NodeParams, node: str, name: str, joints: Iterable[str]) -> bool:
    """Whether ``node`` sets or declares parameter ``name``."""
    known = known_parameters(node, joints)
    return name in node_params(params, node) or (known is not None and name in known)


def write_params_file(params: NodeParams, path: Path) -> Path:
    """Write merged parameters as one ROS 2 params file (nested keys)."""
    doc = {node: {'ros__parameters': _unflatten(p)} for node, p in params.items()}
    Path(path).write_text(yaml.safe_dump(doc, sort_keys=False))
    return Path(path)


@dataclass(frozen=True)
class Scenario:
    """A fully resolved scenario.

    Attributes
    ----------
    name : str
        Scenario id (``sim1`` …) or the params file's stem.
    files : tuple of Path
        The params files, in override order.
    params : dict
        ``{node: {param: value}}`` after ``--set``.
    overrides : tuple of str
        The ``--set`` items applied to the files, in order (what run labels name).
    """

    name: str
    files: tuple[Path, ...]
    params: NodeParams = field(repr=False)
    overrides: tuple[str, ...] = ()
    #: The typed structs, each built once from ``params`` (which a Scenario never changes).
    _typed: dict[Any, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    def _once(self, key: Any, build: Any) -> Any:
        if key not in self._typed:
            self._typed[key] = self._wrap(build)
        return self._typed[key]

    # -- the typed parameters of each node (built once, handed down) ---------------------
    def plant_node(self) -> PlantNodeParams:
        """The plant node's parameters (its declared defaults for what is unset)."""
        node: PlantNodeParams = self._once(
            'plant', lambda: plant_node_params(node_params(self.params, 'plant'), ranges=False)
        )
        return node

    def controller_node(self, joint: str) -> ControllerNodeParams:
        """``<joint>_controller``'s parameters (a baseline's missing gains by its rule)."""
        node: ControllerNodeParams = self._once(
            ('controller', joint),
            lambda: controller_node_params(
                {CONTROLLER_JOINT: joint, **self.controller_params(joint)}, ranges=False
            ),
        )
        return node

    def trajectory_node(self) -> TrajectoryNodeParams:
        """The trajectory node's parameters."""
        node: TrajectoryNodeParams = self._once(
            'trajectory',
            lambda: TrajectoryNodeParams.from_values(
                node_params(self.params, 'trajectory'), strict=False, ranges=False
            ),
        )
        return node

    # -- views used by the simulator and the bringup -----------------------------------
    @property
    def joint_names(self) -> tuple[str, ...]:
        """Joint names of the robot (plant ``joint_names``)."""
        names = self.plant_node().joint_names
        if names is None:
            raise ScenarioError(f'{self.name}: missing parameter plant.{JOINT_NAMES}')
        return names

    @property
    def control_period(self) -> float:
        """ε [s]: the plant's control period (every controller must use the same)."""
        eps = self.plant_node().control_period_s
        if not 0.0 < eps < 1e3:
            raise ScenarioError(f'{self.name}: {_EPS}: must be in (0, 1000) s, got {eps!r}')
        return eps

    @property
    def duration(self) -> float:
        """Simulated duration [s] (plant ``duration_s``)."""
        d = self.plant_node().duration_s
        if not d > 0:
            raise ScenarioError(
                f'{self.name}: plant.{PlantNodeParams.names().duration_s} must be > 0, got {d!r}'
            )
        return d

    def plant_params(self) -> PlantParams:
        """The plant's physical parameters."""
        params: PlantParams = self._once('model', lambda: plant_params_from_ros(self.plant_node()))
        return params

    def law_params(self, joint: str) -> VoltageLawParams:
        """Voltage-law parameters of one joint's controller node."""
        return self._wrap(lambda: law_params_from_ros(self.controller_node(joint)))

    def controller_params(self, joint: str) -> dict[str, Any]:
        """Raw parameters of ``<joint>_controller``; checks ``joint`` and ε agree."""
        node = controller_node_name(joint)
        if node not in self.params:
            raise ScenarioError(f'{self.name}: no parameters for node {node!r}')
        p = node_params(self.params, node)
        if p.get(CONTROLLER_JOINT, joint) != joint:
            raise ScenarioError(
                f'{self.name}: {node}.{CONTROLLER_JOINT} is '
                f'{p.get(CONTROLLER_JOINT)!r}, not {joint!r}'
            )
        c = self._wrap(
            lambda: controller_node_params({CONTROLLER_JOINT: joint, **p}, ranges=False)
        )
        if c.control_period_s != self.control_period:
            raise ScenarioError(
                f'{self.name}: {node}.{_EPS} = {c.control_period_s} differs '
                f"from the plant's {self.control_period}"
            )
        return self._with_baseline_gains(joint, p, c)

    def controller_name(self, joint: str) -> str:
        """The law ``<joint>_controller`` runs (``controller``: voltage, cascade, composite)."""
        return self._wrap(
            lambda: controller_from_ros(node_params(self.params, controller_node_name(joint)))
        )

    def law(self, joint: str) -> Any:
        """The law of one joint, ready to step (VoltageLaw or CascadeLaw)."""
        return self._wrap(lambda: make_law(self.controller_node(joint)))

    def law_gains(self, joint: str) -> tuple[int, Any]:
        """``(kernel kind, packed gain row)`` of one joint's law (the compiled loop's input)."""
        c = self.controller_node(joint)
        name = self._wrap(lambda: controller_from_ros(c))
        built = self._wrap(
            lambda: law_params_from_ros(c) if name == 'voltage' else cascade_params_from_ros(c)
        )
        return KIND[name], built.packed()

    def _with_baseline_gains(
        self, joint: str, p: dict[str, Any], c: ControllerNodeParams
    ) -> dict[str, Any]:
        """A baseline controller's params, gains missing filled in by its tuning rule."""
        name = self._wrap(lambda: controller_from_ros(c))
        if name == 'voltage':
            return p
        rule = baseline_gains(
            self.plant_params(),
            list(self.joint_names).index(joint),
            self.control_period,
            c,
            composite=name == 'composite',
        )
        return {**rule, **p}

    def trajectory_params(self) -> TrajectoryParams:
        """Reference trajectory of the trajectory node."""
        t = self.trajectory_node()
        tp = self._wrap(lambda: trajectory_params_from_ros(t))
        if t.joint_names != self.joint_names:
            raise ScenarioError(
                f'{self.name}: trajectory.{JOINT_NAMES} {list(t.joint_names)} '
                f"differ from the plant's {list(self.joint_names)}"
            )
        return tp

    def sweep(self) -> tuple[str, list[Any]] | None:
        """``(parameter, values)`` when the scenario declares a sweep (Sim 2), else None."""
        s = self.params.get(SWEEP_NODE)
        if not s:
            return None
        return str(s['parameter']), list(s['values'])

    def with_sets(self, sets: Iterable[str]) -> 'Scenario':
        """A copy with ``--set`` overrides applied."""
        sets = list(sets)
        return Scenario(
            self.name, self.files, apply_sets(self.params, sets), self.overrides + tuple(sets)
        )

    def node_params_for_graph(self) -> NodeParams:
        """The params to hand to the node processes (without the sweep block).

        A baseline controller's node gets its tuning rule's gains where none are given.
        """
        out = {n: dict(p) for n, p in self.params.items() if n != SWEEP_NODE}
        cascade = set(CASCADE_GAINS)
        for j in self.joint_names:
            node = controller_node_name(j)
            if node in out and self.controller_name(j) != 'voltage':
                filled = self.controller_params(j)
                out[node].update({k: v for k, v in filled.items() if k in cascade})
        return out

    def _wrap(self, fn: Any) -> Any:
        try:
            return fn()
        except (PlantParameterError, ControllerParameterError, ParamError) as exc:
            raise ScenarioError(f'{self.name}: {exc}') from exc
        except KeyError as exc:
            raise ScenarioError(f'{self.name}: missing parameter {exc}') from exc


def _scenario_path(
    ref: str, cdir: Path, where: str, relative_to: Path | None = None
) -> tuple[str | None, Path]:
    """``(id, path)`` of a scenario id, or ``(None, path)`` of an existing params file."""
    if ref in SCENARIO_NAMES or ref in EXAMPLE_SCENARIOS:
        return ref, cdir / 'scenarios' / f'{ref}.yaml'
    path = Path(ref)
    if relative_to is not None and not path.is_absolute():
        path = relative_to / path
    if not path.is_file():
        known = ', '.join((*SCENARIO_NAMES, *EXAMPLE_SCENARIOS))
        raise ScenarioError(
            f'{where}{ref!r} is neither a scenario ({known}) nor an existing params file'
        )
    return None, path


def _base_of(path: Path, layer: NodeParams) -> str | None:
    """Take the ``fjr_scenario`` block out of ``layer``: the scenario it layers on, or None."""
    block = layer.pop(SCENARIO_NODE, None)
    if block is None:
        return None
    for key in block:
        if key not in SCENARIO_PARAMETERS:
            raise ScenarioError(
                f"{path}: unknown parameter '{SCENARIO_NODE}.{key}' "
                f"({SCENARIO_NODE} holds only 'base')"
            )
    base = block.get('base')
    if not isinstance(base, str) or not base:
        raise ScenarioError(
            f'{path}: {SCENARIO_NODE}.base must name a scenario id or a params file, got {base!r}'
        )
    return base


def resolve_layers(
    scenario: str, robot: str | None = None
) -> tuple[str, list[tuple[Path, NodeParams]]]:
    """Scenario id or path -> ``(name, layers)``: the robot, each base, then the file itself.

    A params file names the scenario it layers on in ``fjr_scenario: {ros__parameters:
    {base: …}}`` (a scenario id, or a params file relative to the naming file); that base is
    loaded before it, and so on down to a file without a base. ``robot``: a robot params file
    or URDF; None: ``config/robot.yaml`` (an example scenario's own robot when the chain
    starts at one of the ids of :data:`EXAMPLE_SCENARIOS`).

    Raises
    ------
    ScenarioError
        If a file is missing or unreadable, its ``fjr_scenario`` block is wrong, or the bases
        loop.
    """
    cdir = config_dir()
    sid, path = _scenario_path(scenario, cdir, '')
    name = sid or path.stem
    chain: list[tuple[Path, NodeParams]] = []
    while True:
        if any(path.resolve() == p.resolve() for p, _ in chain):
            raise ScenarioError(
                f'{chain[-1][0]}: {SCENARIO_NODE}.base leads back to {path} '
                f'(bases: {" <- ".join(str(p) for p, _ in chain)})'
            )
        layer = load_params_file(path)
        chain.append((path, layer))
        base = _base_of(path, layer)
        if base is None:
            break
        sid, path = _scenario_path(base, cdir, f'{path}: {SCENARIO_NODE}.base ', path.parent)
    if robot is None:
        robot_file = cdir / EXAMPLE_SCENARIOS.get(sid or '', 'robot.yaml')
    else:
        robot_file = Path(robot)
        if not robot_file.is_file():
            raise ScenarioError(f'--robot {robot}: no such file')
    return name, [(robot_file, robot_layer(robot_file)), *reversed(chain)]


def load_scenario(scenario: str, sets: Iterable[str] = (), robot: str | None = None) -> Scenario:
    """Load a scenario by id or params-file path and apply ``--set`` overrides.

    The layers (see :func:`resolve_layers`) are checked -- every node and parameter of every
    file known, none required missing -- and merged, later ones winning; ``robot``: the robot
    file to run it on.
    """
    name, layers = resolve_layers(scenario, robot)
    check_keys(layers)
    params = merge(layer for _, layer in layers)
    return Scenario(name, tuple(p for p, _ in layers), params).with_sets(sets)


def baseline_gains(
    plant: PlantParams, i: int, eps: float, p: ControllerNodeParams, composite: bool
) -> dict[str, float]:
    """The ``cascade.*`` gains of joint ``i`` by the baselines' tuning rule.

    Nominal values: the arm's mass matrix at θ = 0 plus the rotor reflected through the gear
    (M̂ = D_ii(0) + J / r²), the plant's stiffness, gear, k_m, R and L, and the controller's
    own ``kb_hat_v_s_per_rad``, ``r_hat_ohm`` (when set) and ``u_max_v``.
    """
    from fjr_controller.params import CASCADE_PARAMETER_FIELDS
    from fjr_robot.dynamics import mass_matrix
    from fjr_sim.tuning_rule import TuningInputs, tuning_rule

    m = plant.motor
    D = mass_matrix(plant.arm, np.zeros(plant.n))
    r = float(m.r[i])
    r_ohm = float(p.r_hat_ohm or m.R[i])
    rule = tuning_rule(
        TuningInputs(
            inertia=float(D[i, i]) + float(m.J[i]) / r**2,
            stiffness=float(m.k[i]),
            r_hat=r,
            km_hat=float(m.km[i]),
            r_ohm_hat=r_ohm,
            l_hat=float(m.L[i]),
            kb_hat=p.kb_hat_v_s_per_rad,
            u_max=p.u_max_v,
            eps=eps,
        ),
        composite=composite,
    )
    return {name: getattr(rule, CASCADE_PARAMETER_FIELDS[name]) for name in CASCADE_GAINS}


def robot_params(robot: str | None = None) -> PlantParams:
    """The plant's physical parameters from a robot file (params file or URDF) or scenario id.

    None: ``config/robot.yaml``. A params file needs a ``plant`` block with every robot
    parameter; a URDF needs the ``<ros2_control>`` values of :data:`fjr_robot.urdf.MOTOR_PARAMS`.

    Raises
    ------
    ScenarioError
        If the file cannot be read or lacks parameters.
    """
    if robot is None or robot in SCENARIO_NAMES or robot in EXAMPLE_SCENARIOS:
        return load_scenario(robot or 'sim1').plant_params()
    path = Path(robot)
    if not path.is_file():
        raise ScenarioError(f'{robot}: no such robot file or scenario id')
    layer = robot_layer(path)
    try:
        return plant_params_of(layer)
    except PlantParameterError as exc:
        raise ScenarioError(f'{path}: {exc}') from exc
