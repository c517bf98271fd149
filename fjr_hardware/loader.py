"""Finding and starting the hardware class the configuration names (a plugin registry).

The plugin string comes from the manager's ``hardware.plugin`` parameter or, when that is
empty, from the ``<ros2_control><hardware><plugin>`` element of the robot description (as
ros2_control's resource manager reads it). It is either a registered name
(:data:`REGISTRY`) or ``package.module:Class`` naming any importable class that subclasses
:class:`~fjr_hardware.interface.HardwareInterface`. The ``<hardware><param name="...">``
entries become :attr:`HardwareInfo.parameters`; the ``<ros2_control><joint>`` names are the
joints, unless the manager is given them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import importlib
from typing import Any, Mapping
import xml.etree.ElementTree as ET

from fjr_hardware.interface import HardwareError, HardwareInfo, HardwareInterface, Mode

#: Registered names -> ``module:Class``.
REGISTRY: dict[str, str] = {
    'fjr/SimPlant': 'fjr_plant.hardware:SimPlant',
    'fjr/Mock': 'fjr_hardware.mock:Mock',
    'fjr/TopicBridge': 'fjr_hardware.topic_bridge:TopicBridge',
    'fjr/Faulty': 'fjr_hardware.faulty:Faulty',
}
#: The plugin when neither the parameter nor the robot description names one.
DEFAULT_PLUGIN = 'fjr/SimPlant'


class HardwareConfigError(ValueError):
    """The configuration names no usable hardware class; the message says why."""


@dataclass(frozen=True)
class HardwareDescription:
    """What a robot description's ``<ros2_control>`` block says about its hardware.

    Attributes
    ----------
    name : str
        The ``<ros2_control name=...>`` ('' without a block).
    plugin : str
        The ``<hardware><plugin>`` text ('' if none).
    parameters : dict of str to str
        The ``<hardware><param>`` entries.
    joint_names : tuple of str
        The ``<ros2_control><joint>`` names, in order.
    """

    name: str = ''
    plugin: str = ''
    parameters: dict[str, str] = field(default_factory=dict)
    joint_names: tuple[str, ...] = ()


def describe(robot_description: str) -> HardwareDescription:
    """The first ``<ros2_control>`` block of a URDF (an empty description without one).

    Raises
    ------
    HardwareConfigError
        When the text is not XML.
    """
    if not robot_description.strip():
        return HardwareDescription()
    try:
        root = ET.fromstring(robot_description)
    except ET.ParseError as exc:
        raise HardwareConfigError(f'robot_description is not XML: {exc}') from exc
    rc = root.find('ros2_control')
    if rc is None:
        return HardwareDescription()
    hw = rc.find('hardware')
    plugin = (hw.findtext('plugin') or '').strip() if hw is not None else ''
    params = {
        p.get('name', ''): (p.text or '').strip()
        for p in (hw.findall('param') if hw is not None else [])
    }
    return HardwareDescription(
        rc.get('name', ''), plugin, params, tuple(j.get('name', '') for j in rc.findall('joint'))
    )


def resolve(plugin: str) -> type[HardwareInterface]:
    """The class a plugin string names.

    Raises
    ------
    HardwareConfigError
        An unknown name, a module that does not import, a missing class, or a class that
        is not a :class:`HardwareInterface`.
    """
    target = REGISTRY.get(plugin, plugin)
    if ':' not in target:
        raise HardwareConfigError(
            f'unknown hardware plugin {plugin!r}: expected one of {", ".join(sorted(REGISTRY))} '
            'or package.module:Class'
        )
    module_name, _, cls_name = target.partition(':')
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise HardwareConfigError(
            f'hardware plugin {plugin!r}: cannot import module {module_name!r}: {exc}'
        ) from exc
    cls = getattr(module, cls_name, None)
    if cls is None:
        raise HardwareConfigError(
            f'hardware plugin {plugin!r}: module {module_name!r} has no {cls_name!r}'
        )
    if not (isinstance(cls, type) and issubclass(cls, HardwareInterface)):
        raise HardwareConfigError(
            f'hardware plugin {plugin!r}: {cls_name} is not a subclass of '
            'fjr_hardware.interface.HardwareInterface (it must implement read and write)'
        )
    return cls


def choose(plugin: str, description: HardwareDescription) -> str:
    """The plugin to use: the parameter, else the description's, else :data:`DEFAULT_PLUGIN`."""
    return plugin or description.plugin or DEFAULT_PLUGIN


def load_hardware(
    plugin: str,
    *,
    joint_names: tuple[str, ...] = (),
    parameters: Mapping[str, Any] | None = None,
    control_period_s: float,
    mode: Mode,
    robot_description: str = '',
    name: str = '',
) -> HardwareInterface:
    """Resolve, build and ``on_init`` the hardware, then ``on_configure`` it.

    ``plugin`` '' takes the robot description's; ``joint_names`` () its ``<ros2_control>``
    joints; ``parameters`` update its ``<hardware><param>`` entries.

    Raises
    ------
    HardwareConfigError
        Naming the plugin and what is wrong (unknown, not a hardware class, no joints,
        a parameter or joint set the class refuses).
    """
    desc = describe(robot_description)
    chosen = choose(plugin, desc)
    cls = resolve(chosen)
    joints = tuple(joint_names) or desc.joint_names
    if not joints:
        raise HardwareConfigError(
            f"hardware {chosen!r}: no joints (set the manager's "
            'joint_names or give a robot description with a '
            '<ros2_control> block)'
        )
    if desc.joint_names and joint_names and tuple(joint_names) != desc.joint_names:
        raise HardwareConfigError(
            f'hardware {chosen!r}: joint_names {list(joint_names)} differ '
            f"from the robot description's {list(desc.joint_names)}"
        )
    params: dict[str, Any] = dict(desc.parameters) if chosen == choose('', desc) else {}
    params.update(parameters or {})
    info = HardwareInfo(
        name=name or desc.name or 'hardware',
        plugin=chosen,
        joint_names=joints,
        parameters=params,
        control_period_s=control_period_s,
        mode=mode,
        robot_description=robot_description,
    )
    try:
        hw = cls()
        hw.on_init(info)
    except (ValueError, TypeError) as exc:
        raise HardwareConfigError(f'hardware {chosen!r}: {exc}') from exc
    try:
        hw.on_configure()
    except (ValueError, TypeError, HardwareError) as exc:
        raise HardwareConfigError(f'hardware {chosen!r}: on_configure failed: {exc}') from exc
    return hw
