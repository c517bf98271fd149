"""The arm following its reference, as a GIF for the report (matplotlib + Pillow).

The recorded θ drives the arm in solid lines, θd in a ghost; link origins and the tool frame
come from the URDF chain (:func:`fjr_robot.urdf.link_frames`), so what is drawn is what
``/tf`` in the bag says.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from fjr_bag.bag_read import Run

#: Frames per second of the GIF and the most frames one GIF gets.
FPS = 8
MAX_FRAMES = 80


def arm_params(run: Run) -> Any:
    """The plant parameters of a run (from its run description), or None."""
    from fjr_robot.from_ros import plant_params_of

    params = run.info.get('params')
    if not params:
        return None
    try:
        return plant_params_of(params)
    except Exception:  # noqa: BLE001 - a bag without the arm: no animation
        return None


def _points(params: Any, q: np.ndarray) -> np.ndarray:
    from fjr_robot.urdf import link_frames

    return np.array([params.arm.base[:3, 3]] + [T[:3, 3] for T in link_frames(params, q)])


def write_arm_gif(run: Run, path: Path, title: str) -> Path | None:
    """Write the animation of one run; None when the run lacks what it needs."""
    from matplotlib.animation import FuncAnimation, PillowWriter
    from matplotlib.figure import Figure

    params = arm_params(run)
    if params is None or run.t.size < 2 or run.theta_d.shape[0] != run.t.size:
        return None
    t = run.t - run.t[0]
    count = int(min(MAX_FRAMES, max(2, t[-1] * FPS)))
    idx = np.unique(np.searchsorted(t, np.linspace(0.0, t[-1], count)))
    actual = [_points(params, run.theta[i]) for i in idx]
    desired = [_points(params, run.theta_d[i]) for i in idx]
    reach = float(np.max(np.abs(np.concatenate(actual + desired)))) * 1.05 or 1.0
    fig = Figure(figsize=(4.6, 4.2))
    ax = fig.add_subplot(projection='3d')
    ax.set_xlim(-reach, reach)
    ax.set_ylim(-reach, reach)
    ax.set_zlim(0.0 if min(p[:, 2].min() for p in actual) >= 0 else -reach, reach)
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')
    ax.set_zlabel('z [m]')
    (ghost,) = ax.plot([], [], [], '--o', color='0.6', alpha=0.5, lw=2, label='θd')
    (arm,) = ax.plot([], [], [], '-o', color='C0', lw=3, label='θ')
    stamp = ax.text2D(0.02, 0.95, '', transform=ax.transAxes)
    ax.legend(loc='upper right', fontsize=8)
    ax.set_title(title, fontsize=9)

    def draw(f: int) -> tuple[Any, ...]:
        for line, pts in ((ghost, desired[f]), (arm, actual[f])):
            line.set_data(pts[:, 0], pts[:, 1])
            line.set_3d_properties(pts[:, 2])
        stamp.set_text(f't = {t[idx[f]]:.2f} s')
        return ghost, arm, stamp

    anim = FuncAnimation(fig, draw, frames=len(idx), blit=False)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    anim.save(str(path), writer=PillowWriter(fps=FPS))
    fig.clear()
    return path
