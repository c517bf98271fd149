"""Hypothesis strategies and helpers shared by the contract's tests (test_contract, test_cdr …)."""

from __future__ import annotations

from hypothesis import strategies as st
import numpy as np

from fjr_bag.bag_write import ROSBAGS_CLASSES, TYPESTORE
from fjr_msgs_py import contract as c
from fjr_msgs_py.convert import NS_PER_S

CLS = ROSBAGS_CLASSES
JS = c.JOINT_STATE_TYPE
TRAJ = c.TRAJECTORY_TYPE
FIELDS = ('position', 'velocity', 'effort')

# names CDR can carry: any non-surrogate code point except NUL
_name = st.text(
    st.characters(blacklist_categories=('Cs',), blacklist_characters='\x00'),
    min_size=1,
    max_size=10,
)
_finite = st.floats(allow_nan=False, allow_infinity=False)
# builtin_interfaces/Time: int32 sec, uint32 nanosec
_cdr_ns = st.integers(0, (2**31 - 1) * NS_PER_S + NS_PER_S - 1)


def _bits(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a, dtype=np.float64).tobytes()


def _cdr(msg: object, typename: str = JS) -> object:
    return TYPESTORE.deserialize_cdr(TYPESTORE.serialize_cdr(msg, typename), typename)


@st.composite
def joint_state_case(draw: st.DrawFn) -> tuple:
    names = draw(st.lists(_name, min_size=1, max_size=8, unique=True))
    n = len(names)
    values = {f: draw(st.lists(_finite, min_size=n, max_size=n)) for f in FIELDS}
    order = draw(st.permutations(range(n)))  # message order
    wanted = draw(st.lists(st.sampled_from(names), min_size=1, max_size=n, unique=True))
    stamp = draw(_cdr_ns)
    return names, values, order, wanted, stamp


def _ser(msg: object, typename: str = JS) -> bytes:
    return bytes(TYPESTORE.serialize_cdr(msg, typename))


# joint lists whose /joint_states names are all distinct (PlantParams rejects the others: see
# test_plant_params_reject_joint_named_like_a_motor)
_joints = st.lists(_name, min_size=1, max_size=4, unique=True).filter(
    lambda js: len(set(c.state_names(js))) == 2 * len(js)
)
