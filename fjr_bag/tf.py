"""``/tf`` for bags: the arm's link frames from θ, as ``tf2_msgs/msg/TFMessage`` CDR bytes.

The frames are the URDF's (:mod:`fjr_robot.urdf`): ``base_link`` → ``link1`` … ``link<n>`` →
``tool0``, each transform the one of its URDF joint at the recorded angle. Serialised with
rosbags' Jazzy typestore (no tf2_msgs Python package is needed), so Foxglove's 3D panel shows
the arm moving from any fjr bag together with ``/robot_description``.
"""

from __future__ import annotations

from typing import Sequence

from rosbags.typesys.store import Typestore
from scipy.spatial.transform import Rotation

from fjr_msgs_py.contract import TF_TYPE
from fjr_msgs_py.convert import NS_PER_S
from fjr_robot.params import PlantParams
from fjr_robot.urdf import joint_transforms


class TfEncoder:
    """CDR bytes of ``/tf`` messages of one arm (the message classes looked up once).

    ``store`` is the rosbags typestore that serialises them (the bag's,
    :data:`fjr_bag.bag_write.TYPESTORE`).
    """

    def __init__(self, params: PlantParams, store: Typestore) -> None:
        self.params = params
        self._store = store
        T = store.types
        self._msg, self._ts = T[TF_TYPE], T['geometry_msgs/msg/TransformStamped']
        self._tf, self._v3 = T['geometry_msgs/msg/Transform'], T['geometry_msgs/msg/Vector3']
        self._quat, self._hdr = T['geometry_msgs/msg/Quaternion'], T['std_msgs/msg/Header']
        self._time = T['builtin_interfaces/msg/Time']

    def encode(self, stamp_ns: int, q: Sequence[float]) -> bytes:
        """The TFMessage of the arm at angles ``q`` [rad], stamped ``stamp_ns``."""
        sec, nsec = divmod(int(stamp_ns), NS_PER_S)
        stamp = self._time(sec=sec, nanosec=nsec)
        transforms = []
        for parent, child, T in joint_transforms(self.params, q):
            x, y, z, w = Rotation.from_matrix(T[:3, :3]).as_quat()
            transforms.append(
                self._ts(
                    header=self._hdr(stamp=stamp, frame_id=parent),
                    child_frame_id=child,
                    transform=self._tf(
                        translation=self._v3(x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])),
                        rotation=self._quat(x=float(x), y=float(y), z=float(z), w=float(w)),
                    ),
                )
            )
        return bytes(self._store.serialize_cdr(self._msg(transforms=transforms), TF_TYPE))
