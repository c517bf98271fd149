"""The offline simulator's fast path: the whole lockstep loop in one compiled call.

For a plain lockstep run (no latency emulation, no per-step hook) the loop of
:func:`fjr_sim.simulate.simulate_to_bag` is, step by step: the plant's sample, each
joint's law on it with the reference at its stamp and dt = ε, one RK4 period with the
voltages held. :func:`lockstep_loop_kernel` runs exactly that inside Numba, calling the very
kernels the nodes call (:func:`fjr_controller.law.law_step_kernel` through ``VoltageLaw``,
:func:`fjr_plant.model.rk4_period_kernel` through ``PlantCore``), and keeps every sample and
every law output in arrays. The bag, the metrics and the compact record are then made from
those arrays, vectorised (:class:`SimArrays`), so a run needs no Python call per step or per
message. The bag it writes is byte-identical to the step-by-step loop's (tested).
"""

from __future__ import annotations

from dataclasses import dataclass
import json
from pathlib import Path
import time
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from fjr_bag.bag_read import Run
from fjr_controller.baselines import GAIN_WIDTH, STATE_WIDTH, cascade_failure, cascade_step_kernel
from fjr_controller.errors import NonFiniteOutputError
from fjr_controller.law import OUTPUT_FIELDS, law_step_kernel, voltage_failure
from fjr_controller.trajectory import window_points
from fjr_jit.jit import dispatcher, lazy_njit
from fjr_msgs_py.cdr import ContractEncoder
from fjr_msgs_py.contract import CONTROLLER_STATE_FIELDS, REFERENCE
from fjr_msgs_py.convert import NS_PER_S, period_ns
from fjr_msgs_py.loop_record import STATE_FIELDS, LoopBlock
from fjr_msgs_py.reference import encode_window, grid_window
from fjr_plant.core import PlantCore
from fjr_plant.disturbance import disturbance_at_step
from fjr_plant.model import rk4_period_kernel
from fjr_robot.sensor import measure_kernel
from fjr_sim.scenario import Scenario

if TYPE_CHECKING:
    from fjr_bag.bag_write import BagWriter

#: Status codes of :func:`lockstep_loop_kernel`.
OK, LAW_NON_FINITE, PLANT_NON_FINITE, PLANT_OUT_OF_BOUNDS = range(4)
_V = OUTPUT_FIELDS.index('v')
#: The law outputs of the controller state, in its fields' order.
_STATE = [OUTPUT_FIELDS.index(f) for f in STATE_FIELDS]


@lazy_njit(cache=True, error_model='numpy')
def lockstep_loop_kernel(
    P: np.ndarray,
    gz: float,
    x: np.ndarray,
    s: np.ndarray,
    eps: float,
    nsub: int,
    phi: np.ndarray,
    theta_d: np.ndarray,
    theta_d_dot: np.ndarray,
    kinds: np.ndarray,
    gains: np.ndarray,
    bounds: np.ndarray,
    ideal: bool,
    sp: np.ndarray,
    prev: np.ndarray,
    X: np.ndarray,
    LO: np.ndarray,
    k0: int,
    k1: int,
) -> tuple[int, int, int]:  # pragma: no cover - numba
    """Steps k0 … k1 − 1 of a lockstep run of N = ``phi.shape[0]`` periods (k1 <= N + 1).

    Step k: the sample x_k, each joint's law on it (dt = ε), and, unless k = N, one RK4
    period to x_{k+1}.

    Parameters
    ----------
    P, gz : the packed plant and gravity (``PlantKernel.packed``, ``.gravity``)
    x : ndarray, shape (5n,)
        State at t_{k0}; updated in place to the state reached.
    s : ndarray, shape (n, 4)
        Each joint's law state (``STATE_FIELDS``); updated in place.
    eps : float
        Control period ε [s]; ``nsub`` RK4 substeps per period.
    phi : ndarray, shape (N,)
        Disturbance φ_k [V] held over period k.
    theta_d, theta_d_dot : ndarray, shape (N + 1, n)
        Reference at the sample stamps [rad], [rad/s].
    kinds : ndarray, shape (n,), int64
        Each joint's law: 0 the voltage law, 1 cascade / composite
        (:data:`fjr_controller.baselines.KIND`).
    gains : ndarray, shape (n, GAIN_WIDTH)
        Each joint's packed gains (``VoltageLawParams.packed`` / ``CascadeParams.packed``,
        zero-padded).
    bounds : ndarray, shape (5n,)
        Divergence bounds (``PlantCore.state_bounds``).
    ideal, sp, prev : bool, ndarray (4,), ndarray (2n,)
        The sensor model (:mod:`fjr_robot.sensor`): ideal (the laws see the state), else its
        packed parameters and the previous measured angles (updated).
    X : ndarray, shape (N + 1, 5n)
        Receives every sample as measured (the true state with ideal sensors).
    LO : ndarray, shape (N + 1, n, 8)
        Receives every law output (``OUTPUT_FIELDS`` order).

    Returns
    -------
    (status, k, joint)
        ``OK`` and k1; or the status code, the step and (for the law) the joint that failed.
    """
    n = P.shape[0]
    steps = phi.shape[0]
    xn = np.empty_like(x)
    v = np.empty(n)
    m = np.empty_like(x)
    for k in range(k0, k1):
        if ideal:
            m[:] = x
        else:
            measure_kernel(x, prev, sp, k, eps, m)
        X[k, :] = m
        for j in range(n):
            if kinds[j] == 0:
                ok = law_step_kernel(
                    gains[j],
                    s[j],
                    theta_d[k, j],
                    theta_d_dot[k, j],
                    m[j],
                    m[n + j],
                    m[2 * n + j],
                    m[3 * n + j],
                    m[4 * n + j],
                    eps,
                    LO[k, j],
                )
            else:
                ok = cascade_step_kernel(
                    gains[j],
                    s[j],
                    theta_d[k, j],
                    theta_d_dot[k, j],
                    m[j],
                    m[n + j],
                    m[2 * n + j],
                    m[3 * n + j],
                    m[4 * n + j],
                    eps,
                    LO[k, j],
                )
            if not ok:
                return LAW_NON_FINITE, k, j
            v[j] = LO[k, j, 0]
        if k == steps:
            break
        if not rk4_period_kernel(P, gz, x, v, phi[k], eps, nsub, False, xn):
            return PLANT_NON_FINITE, k, -1
        for i in range(xn.shape[0]):
            if not np.isfinite(xn[i]) or abs(xn[i]) > bounds[i]:
                return PLANT_OUT_OF_BOUNDS, k, -1
        x[:] = xn
    return OK, k1, -1


@dataclass
class SimArrays:
    """Everything one lockstep run produced, as arrays (step k = row k).

    Attributes
    ----------
    joint_names : list of str
    eps : float
        Control period [s]; stamps are ``k * period_ns``.
    period_ns : int
    x : ndarray, shape (K, 5n)
        State at each sample [θ, θ̇, θm, θ̇m, Ia].
    joint_torque : ndarray, shape (K, n)
        K (r θm − θ) [N m], as the plant's sample has it.
    km : ndarray, shape (n,)
        Motor torque constants [N m/A].
    theta_d, theta_d_dot : ndarray, shape (K, n)
        Reference at each sample.
    law : ndarray, shape (K, n, 8)
        Law outputs (``OUTPUT_FIELDS``) of each sample: every sample kept has its commands.
    reached : int
        The last step the loop began (N; after a law failure, the failing step, whose
        sample is not kept).
    """

    joint_names: list[str]
    eps: float
    period_ns: int
    x: np.ndarray
    joint_torque: np.ndarray
    km: np.ndarray
    theta_d: np.ndarray
    theta_d_dot: np.ndarray
    law: np.ndarray
    reached: int

    @property
    def stamps_ns(self) -> np.ndarray:
        """Sample stamps [ns], shape (K,)."""
        return np.arange(self.x.shape[0], dtype=np.int64) * self.period_ns

    def to_run(self, info: dict[str, Any], path: Path, every: list[int]) -> Run:
        """The :class:`Run` that reading the bag of these arrays back would give."""
        n = len(self.joint_names)
        x, a = self.x, self.x.shape[0]
        t = self.stamps_ns / NS_PER_S
        cs: dict[str, np.ndarray] = {}
        rows = _state_rows(a, every)
        if rows.size:
            for f, _ in CONTROLLER_STATE_FIELDS:
                cs[f] = self.law[rows, :, OUTPUT_FIELDS.index(f)].copy()
            cs['t'] = self.stamps_ns[rows] / NS_PER_S
        return Run(
            path=path,
            info=info,
            joint_names=list(self.joint_names),
            t=t,
            theta=x[:, :n].copy(),
            theta_dot=x[:, n : 2 * n].copy(),
            joint_torque=self.joint_torque,
            theta_m=x[:, 2 * n : 3 * n].copy(),
            theta_m_dot=x[:, 3 * n : 4 * n].copy(),
            motor_torque=self.km * x[:, 4 * n :],
            current=x[:, 4 * n :].copy(),
            t_ref=t.copy(),
            theta_d=self.theta_d,
            theta_d_dot=self.theta_d_dot,
            t_cmd=t[:a].copy(),
            voltage=self.law[:a, :, _V].copy(),
            controller_state=cs,
        )


def save_record(run: Run, path: Path) -> None:
    """The compact record of a run without a bag: ``record.npz`` (NumPy, uncompressed).

    Keys: ``run_info`` (the run description as JSON text), ``joint_names``; ``t_s`` (K,)
    and, (K, n) each, ``theta``, ``theta_dot``, ``theta_m``, ``theta_m_dot``, ``current``,
    ``joint_torque``, ``theta_d``, ``theta_d_dot``; ``t_cmd_s`` and ``voltage``;
    ``controller_state_<field>`` and
    ``controller_state_t_s`` (every n-th step). Units as in the bag: rad, rad/s, A, N m, V, s.
    """
    cs = {
        f'controller_state_{k if k != "t" else "t_s"}': v for k, v in run.controller_state.items()
    }
    np.savez(
        path,
        run_info=np.array(json.dumps(run.info)),
        joint_names=np.array(run.joint_names),
        t_s=run.t,
        theta=run.theta,
        theta_dot=run.theta_dot,
        theta_m=run.theta_m,
        theta_m_dot=run.theta_m_dot,
        current=run.current,
        joint_torque=run.joint_torque,
        theta_d=run.theta_d,
        theta_d_dot=run.theta_d_dot,
        t_cmd_s=run.t_cmd,
        voltage=run.voltage,
        **cs,
    )


def _state_rows(steps: int, every: list[int]) -> np.ndarray:
    """Steps with a controller state of every joint (each joint's own every-n)."""
    if not steps or not all(every):
        return np.zeros(0, dtype=np.int64)
    k = np.arange(steps)
    keep = np.ones(steps, bool)
    for e in every:
        keep &= k % e == 0
    return k[keep]


class FailedRun(Exception):
    """A fast run that stopped early: the arrays up to the failure and the error to raise."""

    def __init__(self, arrays: SimArrays, error: Exception) -> None:
        super().__init__(str(error))
        self.arrays = arrays
        self.error = error


def run_lockstep(
    scenario: Scenario,
    n_steps: int,
    progress: Callable[[int, int, float], None] | None = None,
    chunk_steps: int = 5000,
    on_chunk: Callable[[SimArrays], None] | None = None,
    jit: bool = False,
) -> SimArrays:
    """Run steps 0 … ``n_steps`` of a scenario in lockstep, compiled.

    ``progress(k, n_steps, wall_s)`` is called after every ``chunk_steps`` steps, and so is
    ``on_chunk(arrays)`` with the samples so far (views; an exception it raises ends the run
    there and propagates, e.g. to prune a tuning trial). Chunking does not change the result.
    The loop is :func:`lockstep_loop_kernel` compiled ahead of time (:mod:`fjr_sim.aot`)
    when its module is built for the current sources, else (or with ``jit=True``) by Numba's
    JIT; both give the same arrays bit for bit (tested).

    Raises
    ------
    FailedRun
        When the law or the plant failed at some step: ``.arrays`` holds what was run (as
        far as the step-by-step loop would have recorded it), ``.error`` the error that loop
        raises (:class:`~fjr_robot.errors.PlantDivergedError` or
        :class:`~fjr_controller.errors.NonFiniteOutputError`).
    """
    loop = _loop(jit)
    t_start = time.perf_counter()
    eps = scenario.control_period
    names = list(scenario.joint_names)
    n = len(names)
    params = scenario.plant_params()
    plant = PlantCore(params, eps, warm_up=False)
    kern = plant.kernel
    phi = np.array([disturbance_at_step(params.disturbance, k, eps) for k in range(n_steps)])
    thd, thdd = window_points(scenario.trajectory_params(), 0, n_steps + 1, eps)
    kinds = np.zeros(n, dtype=np.int64)
    gains = np.zeros((n, GAIN_WIDTH))
    for i, joint in enumerate(names):
        kinds[i], row = scenario.law_gains(joint)
        gains[i, : row.size] = row
    X = np.zeros((n_steps + 1, 5 * n))
    LO = np.zeros((n_steps + 1, n, len(OUTPUT_FIELDS)))
    x = plant.x.copy()
    s = np.zeros((n, STATE_WIDTH))
    prev = np.zeros(2 * n)
    packed, bounds, nsub = np.array(kern.packed), plant.state_bounds, kern.substeps(eps)
    m = params.motor

    def arrays(upto: int, reached: int) -> SimArrays:
        x = X[:upto]
        return SimArrays(
            joint_names=names,
            eps=eps,
            period_ns=period_ns(eps),
            x=x,
            joint_torque=m.k * (m.r * x[:, 2 * n : 3 * n] - x[:, :n]),
            km=np.asarray(m.km, dtype=float),
            theta_d=thd[:upto],
            theta_d_dot=thdd[:upto],
            law=LO[:upto],
            reached=reached,
        )

    k0 = 0
    status, k, j = OK, 0, -1
    while k0 <= n_steps:
        k1 = min(n_steps + 1, k0 + chunk_steps)
        status, k, j = loop(
            packed,
            kern.gravity,
            x,
            s,
            eps,
            nsub,
            phi,
            thd,
            thdd,
            kinds,
            gains,
            bounds,
            params.sensor.ideal,
            params.sensor.packed(),
            prev,
            X,
            LO,
            k0,
            k1,
        )
        if status != OK:
            break
        if progress is not None:
            progress(min(k1, n_steps), n_steps, time.perf_counter() - t_start)
        if on_chunk is not None:
            on_chunk(arrays(k1, k1 - 1))
        k0 = k1
    samples = n_steps + 1 if status == OK else (k if status == LAW_NON_FINITE else k + 1)
    if status == OK:
        return arrays(samples, n_steps)
    if status == LAW_NON_FINITE:
        o = LO[k, j]
        error: Exception = NonFiniteOutputError(
            voltage_failure(o) if kinds[j] == 0 else cascade_failure(o)
        )
    else:
        # Replay the failing period through PlantCore: the very error the loop raises.
        replay = PlantCore(params, eps, x0=x, warm_up=False)  # x: the true state at k
        replay.k = k
        try:
            replay.advance(LO[k, :, _V])
        except Exception as exc:  # noqa: BLE001 - PlantDivergedError (or what advance raises)
            error = exc
        else:  # pragma: no cover - the kernel and PlantCore disagree: a bug
            raise AssertionError(f'compiled loop failed at step {k}, PlantCore did not')
    raise FailedRun(arrays(samples, k), error)


def _loop(jit: bool) -> Callable[..., tuple[int, int, int]]:
    """The loop to run: ahead-of-time compiled (:mod:`fjr_sim.aot`), else Numba's JIT."""
    if not jit:
        from fjr_sim import aot

        loop = aot.lockstep_loop()
        if loop is not None:
            return loop
    from fjr_jit.kernel_notice import compile_notice

    compile_notice()
    compiled: Callable[..., tuple[int, int, int]] = dispatcher(lockstep_loop_kernel)
    return compiled


def loop_block(arrays: SimArrays, k0: int, k1: int, every: list[int]) -> LoopBlock:
    """Steps k0 … k1 − 1 of the arrays as the loop records them (every joint commanded)."""
    n = len(arrays.joint_names)
    k = np.arange(k0, k1)
    law = arrays.law[k0:k1]
    stated = np.zeros((k.size, n), bool)
    for i, e in enumerate(every):
        if e:
            stated[:, i] = k % e == 0
    return LoopBlock(
        k0=k0,
        stamps_ns=arrays.stamps_ns[k0:k1],
        x=arrays.x[k0:k1],
        joint_torque=arrays.joint_torque[k0:k1],
        v=law[:, :, _V],
        commanded=np.ones((k.size, n), bool),
        state=law[:, :, _STATE],
        stated=stated,
    )


def write_bag(
    arrays: SimArrays,
    bag: BagWriter,
    scenario: Scenario,
    info: dict[str, Any],
    window_steps: int,
    every: list[int],
) -> None:
    """Write the run's bag from its arrays, as the step-by-step loop writes it.

    The same messages in the same order: the run info, each reference window as the run
    enters the one before it, then per step the loop's messages
    (:func:`~fjr_bag.bag_write.write_loop_block`, a window's steps at a time).
    """
    from fjr_bag.bag_write import BagExtras, write_loop_block

    names = arrays.joint_names
    W = window_steps
    pns = arrays.period_ns
    enc = ContractEncoder(names, STATE_FIELDS)
    K = arrays.x.shape[0]
    traj = scenario.trajectory_params()
    bag.write_run_info(0, info)
    extras = BagExtras(scenario.plant_params(), pns)
    extras.write_description(bag)
    next_window = 0
    k, end = 0, max(K, arrays.reached + 1)
    while k < end:
        while next_window <= k // W + 1:
            pos, vel = window_points(traj, next_window * W, W + 1, arrays.eps)
            bag.write_step(
                0,
                (
                    (
                        REFERENCE,
                        encode_window(grid_window(0, names, next_window * W, pns, pos, vel)),
                    ),
                ),
            )
            next_window += 1
        if k >= K:
            break
        k1 = min(K, (k // W + 1) * W)
        write_loop_block(bag, enc, loop_block(arrays, k, k1, every), extras)
        k = k1
