"""PNG figures of the paper scenario, matching Song & Yang (2023) Figs. 3-8 (matplotlib Agg)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from exo_gym.geometry import rod_from_angle  # noqa: E402

__all__ = ["FIGURES", "write_figures"]

_CM = 100.0

#: File names written by :func:`write_figures`, with the paper figure each one matches.
FIGURES: dict[str, str] = {
    "fig3_geometry.png": "Fig. 3: geometric transformation theta_d(t) -> y_pd(t)",
    "fig4_tracking.png": "Fig. 4: displacement tracking (FTC)",
    "fig5_error.png": "Fig. 5: tracking error and +-k_c (FTC)",
    "fig6_input.png": "Fig. 6: commanded and applied input (FTC)",
    "fig7_tracking_noftc.png": "Fig. 7: displacement tracking without FTC",
    "fig8_error_noftc.png": "Fig. 8: tracking error without FTC",
    "errors_all.png": "tracking error of every controller (not in the paper)",
}


def _fault_shading(ax: Any, rec: dict[str, Any]) -> None:
    t = rec["t"]
    for key, color in (("fault_h", "tab:red"), ("fault_delta", "tab:purple")):
        active = rec[key] != (1.0 if key == "fault_h" else 0.0)
        if active.any():
            ax.fill_between(t, 0, 1, where=active, color=color, alpha=0.08, transform=ax.get_xaxis_transform(), lw=0)


def _finish(fig: Any, ax: Any, rec: dict[str, Any], ylabel: str, title: str, path: Path) -> None:
    """Fault shading, labels, legend; save and close (the common end of the time plots)."""
    _fault_shading(ax, rec)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _tracking(rec: dict[str, Any], title: str, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(7, 3.6))
    ax.plot(rec["t"], rec["y_p_ref"] * _CM, color="tab:red", lw=1.5, label="$y_{pd}$ (desired)")
    ax.plot(rec["t"], rec["y_p"] * _CM, color="tab:blue", lw=1.0, ls="--", label="$y_p$ (actual)")
    _finish(fig, ax, rec, "rod displacement [cm]", title, path)


def _error(rec: dict[str, Any], title: str, path: Path) -> None:
    kc = rec["k_c"] * _CM
    fig, ax = plt.subplots(figsize=(7, 3.6))
    ax.plot(rec["t"], rec["error"] * _CM, color="tab:blue", lw=0.8, label="$e_1 = y_p - y_{pd}$")
    ax.axhline(kc, color="k", ls="--", lw=1.0, label="$\\pm k_c$")
    ax.axhline(-kc, color="k", ls="--", lw=1.0)
    lim = max(1.3 * kc, min(10 * kc, 1.1 * float(np.max(np.abs(rec["error"]))) * _CM))
    ax.set_ylim(-lim, lim)
    _finish(fig, ax, rec, "tracking error [cm]", title, path)


def _inputs(rec: dict[str, Any], title: str, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(7, 3.6))
    ax.plot(rec["t"][1:], rec["u_cmd"][1:], color="tab:blue", lw=0.8, label="$u_c$ (commanded)")
    ax.plot(rec["t"][1:], rec["u"][1:], color="tab:orange", lw=0.8, ls="--", label="$u$ (applied)")
    _finish(fig, ax, rec, "valve input [valve units]", title, path)


def _geometry(rec: dict[str, Any], geometry: Any, path: Path) -> None:
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.6))
    theta = np.radians(np.linspace(55.0, 130.0, 200))
    a1.plot(np.degrees(theta), rod_from_angle(theta, geometry) * _CM, color="tab:red")
    a1.set_xlabel("joint angle $\\theta$ [deg]")
    a1.set_ylabel("rod displacement $y_p$ [cm]")
    a1.set_title("Eqs. (10)-(11)")
    a2.plot(rec["t"], np.degrees(rec["theta_ref"]), color="tab:blue", label="$\\theta_d$ [deg]")
    a2.set_xlabel("t [s]")
    a2.set_ylabel("$\\theta_d$ [deg]", color="tab:blue")
    b2 = a2.twinx()
    b2.plot(rec["t"], rec["y_p_ref"] * _CM, color="tab:red", label="$y_{pd}$ [cm]")
    b2.set_ylabel("$y_{pd}$ [cm]", color="tab:red")
    a2.set_title("desired angle and rod displacement")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _all_errors(records: dict[str, dict[str, Any]], path: Path) -> None:
    fig, ax = plt.subplots(figsize=(7, 3.8))
    kc = None
    for name, rec in records.items():
        kc = rec["k_c"] * _CM
        end = " (terminated)" if rec["terminated"] else ""
        ax.plot(rec["t"], rec["error"] * _CM, lw=0.8, label=name + end)
    if kc is not None:
        ax.axhline(kc, color="k", ls="--", lw=1.0)
        ax.axhline(-kc, color="k", ls="--", lw=1.0)
        ax.set_ylim(-4 * kc, 4 * kc)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("tracking error [cm]")
    ax.set_title("paper scenario: every controller (dashed: $\\pm k_c$)")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_figures(
    records: dict[str, dict[str, Any]],
    out_dir: str | Path,
    geometry: Any,
    *,
    ftc: str = "blf-ftc",
    no_ftc: str = "blf",
) -> list[Path]:
    """Write the PNG figures of :data:`FIGURES` into ``out_dir``; return their paths.

    Args:
        records: per-controller episode records of :func:`baselines.runner.run_episode`.
        out_dir: output directory (created if missing).
        geometry: the env's :class:`~exo_gym.params.GeometryParams`.
        ftc: controller shown in Figs. 4-6.
        no_ftc: controller shown in Figs. 7-8.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    first = next(iter(records.values()))
    _geometry(first, geometry, out / "fig3_geometry.png")
    written.append(out / "fig3_geometry.png")
    if ftc in records:
        rec = records[ftc]
        _tracking(rec, f"{ftc}: displacement tracking", out / "fig4_tracking.png")
        _error(rec, f"{ftc}: tracking error", out / "fig5_error.png")
        _inputs(rec, f"{ftc}: commanded and applied input", out / "fig6_input.png")
        written += [out / "fig4_tracking.png", out / "fig5_error.png", out / "fig6_input.png"]
    if no_ftc in records:
        rec = records[no_ftc]
        _tracking(rec, f"{no_ftc} (no FTC): displacement tracking", out / "fig7_tracking_noftc.png")
        _error(rec, f"{no_ftc} (no FTC): tracking error", out / "fig8_error_noftc.png")
        written += [out / "fig7_tracking_noftc.png", out / "fig8_error_noftc.png"]
    _all_errors(records, out / "errors_all.png")
    written.append(out / "errors_all.png")
    return written
