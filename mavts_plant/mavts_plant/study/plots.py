"""PNG figures of one run, in the spirit of the paper's Figs. 8-17 (matplotlib, Agg backend).

Plots show altitude -z (the world frame {E} has z down) so "up" is up on paper.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402

from mavts_plant.study.metrics import rotation_angle_rad  # noqa: E402
from mavts_plant.study.simulator import SimulationResult  # noqa: E402

DPI = 110
FIGSIZE = (7.0, 4.5)
SPHERE_RESOLUTION = 24


def _euler_zyx_deg(R: np.ndarray) -> np.ndarray:
    """(roll, pitch, yaw) [deg] of rotations (T, 3, 3), ZYX convention (Fig. 15)."""
    roll = np.arctan2(R[:, 2, 1], R[:, 2, 2])
    pitch = -np.arcsin(np.clip(R[:, 2, 0], -1.0, 1.0))
    yaw = np.arctan2(R[:, 1, 0], R[:, 0, 0])
    return np.degrees(np.column_stack([roll, pitch, yaw]))


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def write_figures(result: SimulationResult, out_dir: Path) -> list[Path]:
    """Write all figures of ``result`` into ``out_dir``; returns their paths."""
    s, rs, sc = result.series, result.realised, result.realised.scenario
    t = s.t_s
    label = f"{sc.name} / {result.settings.controller} / seed {result.settings.seed} / T_a {result.actuator.time_constant_s:.3f} s"
    paths: list[Path] = []
    has_nominal = np.any(np.isfinite(s.nominal_position_m))
    tube_r = float(np.nanmax(s.tube_position_m)) if np.any(np.isfinite(s.tube_position_m)) else 0.0

    # Fig. 8/9/20: 3D path with obstacle (and the obstacle inflated by the tube).
    fig = plt.figure(figsize=(6.5, 6.0))
    ax = fig.add_subplot(projection="3d")
    ax.plot(s.position_m[:, 0], s.position_m[:, 1], -s.position_m[:, 2], label="actual p0")
    if has_nominal:
        ax.plot(s.nominal_position_m[:, 0], s.nominal_position_m[:, 1], -s.nominal_position_m[:, 2], "--",
                label="nominal p̄0")
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, SPHERE_RESOLUTION), np.linspace(0, np.pi, SPHERE_RESOLUTION // 2))
    for c, r in zip(rs.obstacle_centres_m, rs.obstacle_radii_m):
        for radius, alpha in ((r, 0.35), (r + tube_r, 0.08)) if tube_r > 0 else ((r, 0.35),):
            ax.plot_surface(c[0] + radius * np.cos(u) * np.sin(v), c[1] + radius * np.sin(u) * np.sin(v),
                            -(c[2] + radius * np.cos(v)), color="red", alpha=alpha, linewidth=0)
    ax.scatter(*rs.goal_position_m[:2], -rs.goal_position_m[2], marker="*", s=80, color="green", label="goal")
    ax.set_xlabel("x [m]"), ax.set_ylabel("y [m]"), ax.set_zlabel("altitude -z [m]")
    ax.set_title(f"3D path ({label})", fontsize=8)
    ax.legend(fontsize=8)
    paths.append(_save(fig, out_dir / "path_3d.png"))

    # Fig. 10: position vs nominal vs goal.
    fig, axes = plt.subplots(3, 1, figsize=FIGSIZE, sharex=True)
    for j, name in enumerate("xyz"):
        axes[j].plot(t, s.position_m[:, j], label="actual")
        if has_nominal:
            axes[j].plot(t, s.nominal_position_m[:, j], "-.", label="nominal")
        axes[j].axhline(rs.goal_position_m[j], color="k", ls=":", label="goal")
        axes[j].set_ylabel(f"{name} [m]")
    axes[0].legend(fontsize=7, ncol=3)
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(f"Position of the system COM ({label})", fontsize=8)
    paths.append(_save(fig, out_dir / "position.png"))

    # Figs. 11-12: attitude error to goal and to the nominal, with the attitude tube.
    fig, ax = plt.subplots(figsize=FIGSIZE)
    ax.plot(t, rotation_angle_rad(np.einsum("ji,tjk->tik", rs.goal_rotation, s.rotation)), label="|log(R_d^T R0)| (to goal)")
    if np.any(np.isfinite(s.nominal_rotation)):
        Q = np.einsum("tji,tjk->tik", s.nominal_rotation, s.rotation)
        e = 0.5 * np.stack([Q[:, 2, 1] - Q[:, 1, 2], Q[:, 0, 2] - Q[:, 2, 0], Q[:, 1, 0] - Q[:, 0, 1]], axis=1)
        ax.plot(t, np.linalg.norm(e, axis=1), label="||e_R̄|| (to nominal)")
        if np.any(np.isfinite(s.tube_attitude)):
            ax.plot(t, s.tube_attitude, "r--", label="tube L_R")
    ax.axhline(sc.attitude_tolerance_rad, color="k", ls=":", label="c2")
    ax.set_xlabel("t [s]"), ax.set_ylabel("[rad]"), ax.legend(fontsize=8)
    ax.set_title(f"Load attitude error ({label})", fontsize=8)
    paths.append(_save(fig, out_dir / "attitude_error.png"))

    # Fig. 13: obstacle clearance; Fig. 9: deviation from the nominal vs the position tube.
    fig, ax = plt.subplots(figsize=FIGSIZE)
    for k, (c, r) in enumerate(zip(rs.obstacle_centres_m, rs.obstacle_radii_m)):
        ax.plot(t, np.linalg.norm(s.position_m - c, axis=1) - r, label=f"clearance to obstacle {k}")
    if has_nominal:
        ax.plot(t, np.linalg.norm(s.position_m - s.nominal_position_m, axis=1), label="||p0 - p̄0||")
        if np.any(np.isfinite(s.tube_position_m)):
            ax.plot(t, s.tube_position_m, "r--", label="position tube")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("t [s]"), ax.set_ylabel("[m]"), ax.legend(fontsize=8)
    ax.set_title(f"Obstacle clearance and tube ({label})", fontsize=8)
    paths.append(_save(fig, out_dir / "clearance_tube.png"))

    # Fig. 14: tilt band.
    fig, ax = plt.subplots(figsize=FIGSIZE)
    ax.plot(t, s.rotation[:, 2, 2], label="e3^T R0 e3")
    lo, hi = sc.constraints.load_tilt_cos
    ax.axhspan(lo, hi, color="red", alpha=0.15, label=f"band [{lo}, {hi}]")
    ax.set_xlabel("t [s]"), ax.set_ylabel("cos(tilt)"), ax.legend(fontsize=8)
    ax.set_title(f"Load tilt constraint ({label})", fontsize=8)
    paths.append(_save(fig, out_dir / "tilt_band.png"))

    # Joint range (14).
    fig, ax = plt.subplots(figsize=FIGSIZE)
    jc = np.einsum("tj,tij->ti", s.rotation[:, :, 2], s.vehicle_rotation[:, :, :, 2])
    for i in range(jc.shape[1]):
        ax.plot(t, jc[:, i], lw=0.9, label=f"vehicle {i + 1}")
    ax.axhline(sc.constraints.joint_cos_min, color="r", ls="--", label="L_c")
    ax.set_xlabel("t [s]"), ax.set_ylabel("e3^T R0^T R_i e3"), ax.legend(fontsize=7, ncol=4)
    ax.set_title(f"Joint range ({label})", fontsize=8)
    paths.append(_save(fig, out_dir / "joint_range.png"))

    # Fig. 17: thrust per vehicle.
    fig, ax = plt.subplots(figsize=FIGSIZE)
    for i in range(s.thrust_actual_N.shape[1]):
        ax.plot(t, s.thrust_actual_N[:, i], lw=0.9, label=f"T_{i + 1}")
    ax.axhline(result.max_thrust_N, color="r", ls="--", label="T_m")
    ax.set_xlabel("t [s]"), ax.set_ylabel("thrust [N]"), ax.legend(fontsize=7, ncol=4)
    ax.set_title(f"Actual thrust of each vehicle ({label})", fontsize=8)
    paths.append(_save(fig, out_dir / "thrust.png"))

    # Figs. 15-16: commanded vs actual attitude of vehicle 1 and its tracking error.
    fig, axes = plt.subplots(2, 1, figsize=FIGSIZE, sharex=True)
    cmd, act = _euler_zyx_deg(s.vehicle_rotation_cmd[:, 0]), _euler_zyx_deg(s.vehicle_rotation[:, 0])
    for j, name in enumerate(("roll", "pitch", "yaw")):
        line, = axes[0].plot(t, cmd[:, j], "--", lw=0.9, label=f"{name} cmd")
        axes[0].plot(t, act[:, j], color=line.get_color(), lw=0.9, label=f"{name}")
    axes[0].set_ylabel("[deg]"), axes[0].legend(fontsize=6, ncol=3)
    err = rotation_angle_rad(np.einsum("tji,tjk->tik", s.vehicle_rotation_cmd[:, 0], s.vehicle_rotation[:, 0]))
    axes[1].plot(t, err)
    axes[1].set_ylabel("|log(R̄_1^T R_1)| [rad]"), axes[1].set_xlabel("t [s]")
    axes[0].set_title(f"Vehicle 1: commanded vs actual attitude ({label})", fontsize=8)
    paths.append(_save(fig, out_dir / "vehicle1_attitude.png"))
    return paths
