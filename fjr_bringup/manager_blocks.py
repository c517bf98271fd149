"""The manager's lockstep steps in blocks of the compiled loop (fjr/SimPlant, built-in laws).

In lockstep with fjr/SimPlant and every hosted controller one of fjr's own laws (the
voltage law, the cascade or composite baseline), a step of the controller manager is exactly
a step of the offline simulator's loop: the sample of the model (sensor model included),
each joint's law on it, one RK4 period. :class:`CompiledBlocks` runs a block of such steps
in :func:`fjr_sim.fastsim.lockstep_loop_kernel` compiled ahead of time (the machine code
``fjr simulate`` runs) instead of one Python ``read``/``update``/``write`` per step.
``fjr run --composed`` hands the manager one (:func:`compiled_blocks`; the manager's package
stands below this one), and :meth:`fjr_manager.core.ManagerCore.step_block` drives it: it
hands each block's record to the bag writer, publishes ``/clock`` as the steps would, and
leaves the hardware, the laws, the statistics and the loop as the step-by-step path leaves
them, so the next step may take either path.

A block is run only while nothing but the plain step could happen: no emergency stop, no
held joint, no fault, no live subscriber to the loop's topics, no gain change pending, no
repeated sample, every joint's reference there; it stops where the reference received
ends (the manager then awaits it without reading the sample). A block whose loop reports a
failure (a non-finite output, the plant beyond its bounds) is undone and its steps are run
again one by one, which raise the error the step-by-step path raises. ``test_manager.py``
proves the bags of both paths bit-identical to ``fjr simulate``'s.
"""

from __future__ import annotations

import time
from typing import Any, Callable, Sequence

import numpy as np

from fjr_controller.baselines import GAIN_WIDTH, STATE_WIDTH, CascadeLaw
from fjr_controller.law import OUTPUT_FIELDS, LawOutput, VoltageLaw
from fjr_msgs_py.loop_record import STATE_FIELDS, LoopBlock
from fjr_plant.disturbance import disturbance_at_step
from fjr_plant.hardware import SimPlant

#: The compiled loop's signature (:func:`fjr_sim.fastsim.lockstep_loop_kernel`).
CompiledLoop = Callable[..., tuple[int, int, int]]
#: The loop's status for a block run to its end.
OK = 0
#: Kernel kind of each built-in law class (:data:`fjr_controller.controllers.KIND`).
KINDS = {VoltageLaw: 0, CascadeLaw: 1}
_V = OUTPUT_FIELDS.index('v')
_SAT = OUTPUT_FIELDS.index('saturated')
_STATE = [OUTPUT_FIELDS.index(f) for f in STATE_FIELDS]


class CompiledBlocks:
    """Runs blocks of a lockstep manager's steps in the compiled loop (module docstring).

    Parameters
    ----------
    loop : CompiledLoop
        The compiled lockstep loop.
    hardware : SimPlant
        The manager's hardware.
    controllers : sequence
        The hosted controllers (each with its ``law``), in joint order.
    n_steps : int
        The run's last step N (the loop's arrays hold N + 1 samples).
    """

    def __init__(
        self, loop: CompiledLoop, hardware: SimPlant, controllers: Sequence[Any], n_steps: int
    ) -> None:
        self.loop, self.hw, self.controllers = loop, hardware, list(controllers)
        core = hardware.core
        n, eps = core.n, core.eps
        self.n, self.eps, self.N = n, eps, int(n_steps)
        self.kinds = np.array([KINDS[type(c.law)] for c in self.controllers], dtype=np.int64)
        self.phi = np.array(
            [disturbance_at_step(core.params.disturbance, k, eps) for k in range(self.N)]
        )
        self.thd = np.zeros((self.N + 1, n))
        self.thdd = np.zeros((self.N + 1, n))
        self.X = np.zeros((self.N + 1, 5 * n))
        self.LO = np.zeros((self.N + 1, n, len(OUTPUT_FIELDS)))
        kern = core.kernel
        self.packed, self.gz = np.array(kern.packed), kern.gravity
        self.nsub, self.bounds = kern.substeps(eps), core.state_bounds
        sensor = core.params.sensor
        self.ideal, self.sp = bool(sensor.ideal), np.asarray(sensor.packed(), dtype=float)
        m = core.params.motor
        self.r, self.k_spring = m.r, m.k
        self.failed = False  # a block failed once: the rest of the run goes step by step

    @staticmethod
    def eligible(hardware: Any, controllers: Sequence[Any], mode: str) -> bool:
        """Whether a run may use compiled blocks: lockstep, fjr/SimPlant, built-in laws."""
        return (
            mode == 'lockstep'
            and type(hardware) is SimPlant
            and hardware.info.mode == 'lockstep'
            and all(type(getattr(c, 'law', None)) in KINDS for c in controllers)
        )

    def references(self, k0: int, k_max: int, period_ns: int) -> int:
        """Fill the reference of steps k0 … from the windows received; the first step without."""
        for k in range(k0, k_max):
            stamp = k * period_ns
            for j, c in enumerate(self.controllers):
                ref = c.reference(stamp)
                if ref is None:
                    return k
                self.thd[k, j], self.thdd[k, j] = ref
        return k_max

    def run(self, loop: Any, k0: int, k1: int) -> bool:
        """Steps k0 … k1 − 1 in the compiled loop; False (nothing changed) if it failed.

        ``loop`` (the manager's :class:`~fjr_manager.loop.ControlLoop`) decides whether a
        repeated sample needs its frozen-sample check (:meth:`repeats`).

        Before: the hardware at step k0 − 1 with the last command pending, or at k0 (step
        0, or after a block). After: the model at k1 (the last command integrated over its
        period), each law's state and output those of step k1 − 1.
        """
        core, hw = self.hw.core, self.hw
        if core.k == k0 - 1:  # what read(k0) does first: the pending command's period
            try:
                core.advance(hw.pending_voltage)
            except Exception:  # noqa: BLE001 - read(k0) step by step raises it again
                self.failed = True
                return False
        if core.k != k0:
            return False
        x = np.array(core.x, dtype=float)
        prev = core.previous_measurement
        s = np.zeros((self.n, STATE_WIDTH))
        gains = np.zeros((self.n, GAIN_WIDTH))
        for j, c in enumerate(self.controllers):
            st, g = c.law.state, c.law.packed_gains
            s[j, : st.size], gains[j, : g.size] = st, g
        status, _, _ = self.loop(
            self.packed,
            self.gz,
            x,
            s,
            self.eps,
            self.nsub,
            self.phi,
            self.thd,
            self.thdd,
            self.kinds,
            gains,
            self.bounds,
            self.ideal,
            self.sp,
            prev,
            self.X,
            self.LO,
            k0,
            k1,
        )
        if status != OK or not np.isfinite(self.X[k0:k1]).all() or self.repeats(loop, k0, k1):
            self.failed = True
            return False
        # after the last step's period (none after the run's last sample, N)
        hw.resume(x, min(k1, self.N), prev, self.LO[k1 - 1, :, _V])
        for j, c in enumerate(self.controllers):
            c.law.resume(s[j], self.LO[k1 - 1, j])
            o = self.LO[k1 - 1, j].tolist()
            c.last_output = LawOutput(
                **{**dict(zip(OUTPUT_FIELDS, o)), 'saturated': bool(o[_SAT])}
            )
            c.steps += k1 - k0
            c.contract_problem = ''
            c.saturated_steps += int(np.count_nonzero(self.LO[k0:k1, j, _SAT]))
        return True

    def block(self, k0: int, k1: int, period_ns: int) -> LoopBlock:
        """The record of steps k0 … k1 − 1 (every joint commanded)."""
        n = self.n
        x = self.X[k0:k1].copy()
        k = np.arange(k0, k1)
        stated = np.zeros((k.size, n), bool)
        for j, c in enumerate(self.controllers):
            if c.state_every:
                stated[:, j] = k % c.state_every == 0
        return LoopBlock(
            k0=k0,
            stamps_ns=k.astype(np.int64) * period_ns,
            x=x,
            joint_torque=self.k_spring * (self.r * x[:, 2 * n : 3 * n] - x[:, :n]),
            v=self.LO[k0:k1, :, _V].copy(),
            commanded=np.ones((k.size, n), bool),
            state=self.LO[k0:k1][:, :, _STATE].copy(),
            stated=stated,
        )

    def account(self, loop: Any, k0: int, k1: int, period_ns: int, wall_ns: int) -> None:
        """The control loop's bookkeeping of steps k0 … k1 − 1, as each step leaves it.

        Each step's execution time is the block's wall time shared out evenly.
        """
        n = self.n
        each = max(1, wall_ns // (k1 - k0))
        v = self.LO[:, :, _V]
        loop.stats.record_block(
            np.arange(k0, k1, dtype=np.int64) * period_ns,
            time.perf_counter_ns() - wall_ns,
            each,
            v[k0:k1],
        )
        x = self.X[k1 - 1]
        loop.ran_outside(
            k0 * period_ns,
            (k1 - 1) * period_ns,
            k1 - k0,
            v[k1 - 1],
            np.concatenate((x, self.k_spring * (self.r * x[2 * n : 3 * n] - x[:n]))),
        )

    def repeats(self, loop: Any, k0: int, k1: int) -> bool:
        """Whether a joint angle repeats between consecutive samples of the block.

        (Then the frozen-sample check of the step-by-step path decides: the block is undone.)
        """
        if not loop.frozen_periods:
            return False
        n = self.n
        th = self.X[k0:k1, :n]
        prev = loop.previous_angles
        first = prev is not None and (th[0] == prev).any()
        return bool(first or (th[1:] == th[:-1]).any())


def compiled_blocks(manager: Any) -> CompiledBlocks | None:
    """Blocks for a lockstep manager (:class:`fjr_manager.node.ControllerManager`), or None.

    None unless the run allows them (:meth:`CompiledBlocks.eligible`, a run length, the
    loop's record at the source) and the ahead-of-time loop is built for the current sources
    (never Numba's JIT here, whose loading would cost more than it saves; ``FJR_AOT=0``: none).
    """
    import io

    from fjr_sim import aot

    if (
        manager.n_steps <= 0
        or manager.record is None
        or not CompiledBlocks.eligible(manager.loop.hardware, manager.controllers, manager.mode)
    ):
        return None
    loop = aot.lockstep_loop(stream=io.StringIO())
    if loop is None:
        return None
    return CompiledBlocks(loop, manager.loop.hardware, manager.controllers, manager.n_steps)
