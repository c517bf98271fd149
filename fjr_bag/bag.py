"""fjr bags (rosbag2 directories, MCAP storage, Jazzy message definitions): the public names.

The code is split by concern -- :mod:`fjr_bag.bag_write` (writer, ``metadata.yaml``,
QoS), :mod:`fjr_bag.bag_read` (:func:`read_run`, :class:`Run`),
:mod:`fjr_bag.bag_recover` (unfinalised bags) and :mod:`fjr_bag.mcap_write` (the MCAP
file); fjr's own modules import from those. This module re-exports their public names for
scripts and notebooks that import ``fjr_bag.bag``.
"""

from fjr_bag.bag_read import BagMalformedWarning, BagRecoveredWarning, Run, read_run
from fjr_bag.bag_recover import McapMessage, RecoveredMcap, recover_mcap
from fjr_bag.bag_write import (
    ROSBAGS_CLASSES,
    TYPESTORE,
    BagExtras,
    BagWriter,
    bag_metadata,
    qos_profile,
)

__all__ = [
    'BagExtras',
    'BagMalformedWarning',
    'BagRecoveredWarning',
    'BagWriter',
    'McapMessage',
    'ROSBAGS_CLASSES',
    'RecoveredMcap',
    'Run',
    'TYPESTORE',
    'bag_metadata',
    'qos_profile',
    'read_run',
    'recover_mcap',
]
