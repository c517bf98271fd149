"""The names of the per-joint laws (``controller`` parameter), importable without NumPy."""

from __future__ import annotations

#: Controllers a controller node (and ``fjr simulate --controller``) can run.
CONTROLLERS: tuple[str, ...] = ('voltage', 'cascade', 'composite')
#: Kernel codes of the controllers (:func:`fjr_sim.fastsim.lockstep_loop_kernel`).
KIND = {'voltage': 0, 'cascade': 1, 'composite': 1}
