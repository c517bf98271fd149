"""The loop's own record: each step's sample, commands and controller states (ROS-free).

What a control step did is known where it happens: :class:`StepRecord` keeps it, one row
per step, in preallocated arrays, and hands it over a block at a time
(:class:`LoopBlock`) to whoever writes the bag
(:func:`fjr_bag.bag_write.write_loop_block`: the loop's messages, encoded vectorised).
The offline simulator's loops and the controller manager in lockstep record this way, so
the loop's topics of their bags are the same bytes, and nothing of the loop's own data
travels through DDS to reach the bag.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from fjr_msgs_py.contract import CONTROLLER_STATE_FIELDS

#: Steps a :class:`StepRecord` holds before :attr:`StepRecord.full` says it is time to hand
#: them over (a block of about 0.3 MB for three joints).
BLOCK_STEPS = 1000
#: The controller-state fields, in the order of ``/<joint>/controller_state``.
STATE_FIELDS = tuple(f for f, _ in CONTROLLER_STATE_FIELDS)


@dataclass
class LoopBlock:
    """Consecutive steps of a run, as arrays (row i: the sample stamped ``stamps_ns[i]``).

    Attributes
    ----------
    k0 : int
        Index of the first row's sample, counted from the run's first sample (0).
    stamps_ns : ndarray, shape (B,), int64
        Sample stamps [ns].
    x : ndarray, shape (B, 5n)
        The samples: [θ, θ̇, θm, θ̇m, Ia] blocks of n (rad, rad/s, A).
    joint_torque : ndarray, shape (B, n)
        Joint torque of the samples [N m].
    v : ndarray, shape (B, n)
        The command of each joint [V] (what was written).
    commanded : ndarray, shape (B, n), bool
        Whether the joint has a command message for the sample.
    state : ndarray, shape (B, n, F)
        Controller-state values (:data:`STATE_FIELDS` order) where ``stated``.
    stated : ndarray, shape (B, n), bool
        Whether the joint has a controller-state message for the sample.
    """

    k0: int
    stamps_ns: np.ndarray
    x: np.ndarray
    joint_torque: np.ndarray
    v: np.ndarray
    commanded: np.ndarray
    state: np.ndarray
    stated: np.ndarray

    def __len__(self) -> int:
        return int(self.stamps_ns.shape[0])


class StepRecord:
    """Rows of :class:`LoopBlock` filled one step at a time.

    Parameters
    ----------
    n : int
        Joints.
    block_steps : int
        Rows held before :attr:`full` (the buffer grows if more are added).
    """

    def __init__(self, n: int, block_steps: int = BLOCK_STEPS) -> None:
        self.n = n
        self._cap = max(1, int(block_steps))
        self._alloc(self._cap)
        self._rows = 0
        self._k0 = 0

    def _alloc(self, rows: int) -> None:
        n, f = self.n, len(STATE_FIELDS)
        self._stamps = np.zeros(rows, np.int64)
        self._m = np.zeros((rows, 6 * n))  # θ, θ̇, θm, θ̇m, Ia, torque
        self._v = np.zeros((rows, n))
        self._cmd = np.zeros((rows, n), bool)
        self._state = np.zeros((rows, n, f))
        self._stated = np.zeros((rows, n), bool)

    def __len__(self) -> int:
        return self._rows

    @property
    def full(self) -> bool:
        """True once ``block_steps`` rows are held."""
        return self._rows >= self._cap

    def add(
        self,
        k: int,
        sample: Any,
        v: Sequence[float] | np.ndarray,
        commanded: Sequence[bool],
        states: Sequence[Any | None],
    ) -> None:
        """One step: its sample (a ``JointSample``), commands and controller states.

        Parameters
        ----------
        k : int
            The sample's index from the run's first sample (rows must be consecutive).
        sample : JointSample
        v : array_like, shape (n,)
            The commands [V].
        commanded : sequence of bool
            Per joint: a command message for this sample.
        states : sequence
            Per joint: the law's output (``LawOutput``: its :data:`STATE_FIELDS`) when a
            controller-state message goes with the sample, else None.
        """
        i = self._rows
        if i == self._m.shape[0]:
            self._grow()
        if i == 0:
            self._k0 = k
        self._stamps[i] = sample.stamp_ns
        self._m[i] = np.concatenate(
            (
                sample.theta,
                sample.theta_dot,
                sample.theta_m,
                sample.theta_m_dot,
                sample.current,
                sample.joint_torque,
            )
        )
        self._v[i] = v
        self._cmd[i] = commanded
        for j, out in enumerate(states):
            self._stated[i, j] = out is not None
            if out is not None:
                self._state[i, j] = [float(getattr(out, f)) for f in STATE_FIELDS]
        self._rows = i + 1

    def _grow(self) -> None:
        old = (self._stamps, self._m, self._v, self._cmd, self._state, self._stated)
        self._alloc(2 * old[0].shape[0])
        for new, a in zip(
            (self._stamps, self._m, self._v, self._cmd, self._state, self._stated), old
        ):
            new[: a.shape[0]] = a

    def take(self) -> LoopBlock | None:
        """The rows held (copies), and the record emptied; None when it holds none."""
        r, n = self._rows, self.n
        if not r:
            return None
        m = self._m[:r]
        block = LoopBlock(
            k0=self._k0,
            stamps_ns=self._stamps[:r].copy(),
            x=m[:, : 5 * n].copy(),
            joint_torque=m[:, 5 * n :].copy(),
            v=self._v[:r].copy(),
            commanded=self._cmd[:r].copy(),
            state=self._state[:r].copy(),
            stated=self._stated[:r].copy(),
        )
        self._stated[:r] = False
        self._rows = 0
        return block
