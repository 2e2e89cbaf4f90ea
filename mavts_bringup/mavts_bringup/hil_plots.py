"""PNG figures of a HIL run from its recording (matplotlib, Agg backend).

One figure per file in the run directory: ``hil_path.png`` (x-y and x-z of
the system COM with the obstacles and the goal), ``hil_position.png``
(position vs nominal vs goal per axis), ``hil_tilt.png`` (e3'R0e3 with the
band), ``hil_joint.png`` (joint cosine e3'R0'R_i e3 per vehicle with L_c),
``hil_thrust.png`` (commanded and actual thrust per vehicle with T_m),
``hil_solve_time.png`` (NMPC solve time per status message) and
``hil_link.png`` (vehicles online). Time axes: seconds from the first load state.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from mavts_plant.monitors import joint_cos, tilt_cos

from mavts_bringup.hil_metrics import HilSeries, HilTargets

FIGURE_SIZE_IN = (8.0, 4.5)
DPI = 100


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    _pyplot().close(fig)
    return path


def _nominal_start_points(series: HilSeries) -> np.ndarray:
    """First point p_bar(t_k) of every nominal trajectory, (K, 3) [m; {E}]."""
    points = [p[0] for p in series.nominal_position_m if p.shape[0]]
    return np.array(points).reshape(-1, 3)


def write_hil_figures(series: HilSeries, targets: HilTargets, out_dir: str | Path) -> list[Path]:
    """Write the figures into ``out_dir``; returns their paths."""
    plt = _pyplot()
    out = Path(out_dir)
    t0 = series.t0_s
    t = series.state_t_s - t0
    p = series.position_m
    written = []

    fig, axes = plt.subplots(1, 2, figsize=FIGURE_SIZE_IN)
    for ax, (i, j, label) in zip(axes, ((0, 1, "y"), (0, 2, "z (down)"))):
        ax.plot(p[:, i], p[:, j], label="p0")
        for c, r in zip(targets.obstacle_centres_m, targets.obstacle_radii_m):
            ax.add_patch(plt.Circle((c[i], c[j]), r, color="r", alpha=0.3))
        ax.plot(targets.goal_position_m[i], targets.goal_position_m[j], "k*", label="goal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel(f"{label} [m]")
        ax.set_aspect("equal", adjustable="datalim")
    axes[1].invert_yaxis()  # z down: up is up on the page
    axes[0].legend()
    written.append(_save(fig, out / "hil_path.png"))

    fig, axes = plt.subplots(3, 1, sharex=True, figsize=FIGURE_SIZE_IN)
    nominal = _nominal_start_points(series)
    for k, ax in enumerate(axes):
        ax.plot(t, p[:, k], label="p0")
        if nominal.size:
            ax.plot(series.nominal_t_s - t0, nominal[:, k], "--", label="p_bar")
        ax.axhline(targets.goal_position_m[k], color="k", lw=0.8, label="goal")
        ax.set_ylabel(f"{'xyz'[k]} [m]")
    axes[0].legend(loc="upper right")
    axes[-1].set_xlabel("t [s]")
    written.append(_save(fig, out / "hil_position.png"))

    fig, ax = plt.subplots(figsize=FIGURE_SIZE_IN)
    ax.plot(t, tilt_cos(series.rotation))
    for bound in (targets.limits.tilt_cos_lo, targets.limits.tilt_cos_hi):
        ax.axhline(bound, color="r", ls="--")
    ax.set(xlabel="t [s]", ylabel="e3' R0 e3 [-]", title="load tilt band")
    written.append(_save(fig, out / "hil_tilt.png"))

    if series.vehicle_t_s.size:
        k = np.clip(np.searchsorted(series.vehicle_t_s, series.state_t_s, side="right") - 1, 0, None)
        fig, ax = plt.subplots(figsize=FIGURE_SIZE_IN)
        jc = joint_cos(series.rotation, series.vehicle_rotation[k])
        for i in range(jc.shape[1]):
            ax.plot(t, jc[:, i], label=f"vehicle {i + 1}")
        ax.axhline(targets.limits.joint_cos_min, color="r", ls="--", label="L_c")
        ax.set(xlabel="t [s]", ylabel="e3' R0' R_i e3 [-]", title="joint range (14)")
        ax.legend()
        written.append(_save(fig, out / "hil_joint.png"))

        fig, ax = plt.subplots(figsize=FIGURE_SIZE_IN)
        for i in range(series.vehicle_thrust_N.shape[1]):
            line, = ax.plot(series.vehicle_t_s - t0, series.vehicle_thrust_N[:, i], label=f"T_{i + 1} actual")
            if series.setpoint_t_s.size:
                ax.plot(series.setpoint_t_s - t0, series.setpoint_thrust_N[:, i], ":", color=line.get_color(),
                        label=f"T_{i + 1} command")
        ax.axhline(targets.limits.max_thrust_N, color="r", ls="--", label="T_m")
        ax.set(xlabel="t [s]", ylabel="thrust [N]")
        ax.legend(ncol=2, fontsize="small")
        written.append(_save(fig, out / "hil_thrust.png"))

    fig, ax = plt.subplots(figsize=FIGURE_SIZE_IN)
    ax.plot(series.status_t_s - t0, series.solve_time_s * 1e3, ".")
    ax.set(xlabel="t [s]", ylabel="NMPC solve time [ms]")
    written.append(_save(fig, out / "hil_solve_time.png"))

    fig, ax = plt.subplots(figsize=FIGURE_SIZE_IN)
    ax.step(series.link_t_s - t0, series.link_online, where="post", label="online")
    ax.step(series.link_t_s - t0, series.link_total, where="post", ls="--", label="known")
    ax.set(xlabel="t [s]", ylabel="vehicles", title="Swarmlink link health")
    ax.legend()
    written.append(_save(fig, out / "hil_link.png"))
    return written
