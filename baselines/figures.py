"""PNG figures (matplotlib Agg): the paper scenario as Song & Yang (2023) Figs. 3-8, and the benchmark's bars and fault panels."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from exo_gym.geometry import rod_from_angle  # noqa: E402
from exo_gym.references import paper_reference  # noqa: E402

__all__ = ["FIGURES", "benchmark_bars", "bootstrap_interval", "fault_small_multiples", "write_figures"]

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


def _geometry(t_end_s: float, dt: float, geometry: Any, path: Path) -> np.ndarray:
    """Left: Eqs. (10)-(11); right: the paper's reference over the whole episode [0, t_end] (returns its t)."""
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.6))
    theta = np.radians(np.linspace(55.0, 130.0, 200))
    a1.plot(np.degrees(theta), rod_from_angle(theta, geometry) * _CM, color="tab:red")
    a1.set_xlabel("joint angle $\\theta$ [deg]")
    a1.set_ylabel("rod displacement $y_p$ [cm]")
    a1.set_title("Eqs. (10)-(11)")
    t = np.arange(0.0, t_end_s + 0.5 * dt, dt)
    theta_d = paper_reference()(t)
    a2.plot(t, np.degrees(theta_d), color="tab:blue", label="$\\theta_d$ [deg]")
    a2.set_xlabel("t [s]")
    a2.set_ylabel("$\\theta_d$ [deg]", color="tab:blue")
    a2.set_xlim(0.0, t_end_s)
    b2 = a2.twinx()
    b2.plot(t, rod_from_angle(theta_d, geometry) * _CM, color="tab:red", label="$y_{pd}$ [cm]")
    b2.set_ylabel("$y_{pd}$ [cm]", color="tab:red")
    a2.set_title("desired angle and rod displacement")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return t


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
    t_end_s: float | None = None,
) -> list[Path]:
    """Write the PNG figures of :data:`FIGURES` into ``out_dir``; return their paths.

    Args:
        records: per-controller episode records of :func:`baselines.runner.run_episode`.
        out_dir: output directory (created if missing).
        geometry: the env's :class:`~exo_gym.params.GeometryParams`.
        ftc: controller shown in Figs. 4-6.
        no_ftc: controller shown in Figs. 7-8.
        t_end_s: episode length for Fig. 3's reference (default: the longest record).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    longest = max(records.values(), key=lambda r: float(r["t"][-1]))
    dt = float(longest["t"][1] - longest["t"][0]) if len(longest["t"]) > 1 else 5e-4
    _geometry(float(longest["t"][-1]) if t_end_s is None else float(t_end_s), dt, geometry, out / "fig3_geometry.png")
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


# -- benchmark figures -----------------------------------------------------------------------------
def bootstrap_interval(
    values: np.ndarray, stat: Any, weights: np.ndarray | None = None, n_boot: int = 1000, seed: int = 0
) -> tuple[float, float]:
    """95 % percentile-bootstrap interval of ``stat(values[idx], weights[idx])`` over resampled episodes."""
    v = np.asarray(values, dtype=float)
    w = np.ones_like(v) if weights is None else np.asarray(weights, dtype=float)
    if v.size == 0:
        return (np.nan, np.nan)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, v.size, size=(n_boot, v.size))
    boots = np.array([stat(v[i], w[i]) for i in idx])
    return float(np.percentile(boots, 2.5)), float(np.percentile(boots, 97.5))


def _pooled_rms(v: np.ndarray, w: np.ndarray) -> float:
    return float(np.sqrt(np.sum(v * v * w) / np.sum(w)))


def _pooled_mean(v: np.ndarray, w: np.ndarray) -> float:
    return float(np.sum(v * w) / np.sum(w))


def _cvar10(v: np.ndarray, w: np.ndarray) -> float:
    k = max(1, int(np.ceil(0.1 * v.size - 1e-9)))
    return float(np.sort(v)[::-1][:k].mean())


def _mean(v: np.ndarray, w: np.ndarray) -> float:
    return float(np.mean(v))


#: Panels of :func:`benchmark_bars`: (summary key, per-episode key, statistic, scale, label, y scale).
BAR_PANELS = (
    ("rmse_m", "rmse_m", _pooled_rms, 1e3, "rmse_m [mm]", "log"),
    ("rmse_cvar10_m", "rmse_m", _cvar10, 1e3, "rmse_cvar10_m [mm] (worst 10 %)", "log"),
    ("max_abs_error_m_mean", "max_abs_error_m", _mean, 1e3, "max_abs_error_m_mean [mm]", "log"),
    ("violation_fraction", "violation_fraction", _pooled_mean, 1.0, "violation_fraction", "symlog"),
    ("success_rate", "success", _mean, 1.0, "success_rate", "linear"),
    ("u_cmd_tv_mean", "u_cmd_tv", _mean, 1.0, "u_cmd_tv_mean [valve units]", "log"),
)


def benchmark_bars(
    summary: dict[str, dict[str, Any]], per_seed: dict[str, list[dict[str, Any]]], path: Path, title: str = ""
) -> Path:
    """One panel per main metric, one bar per method; error bars: 95 % bootstrap over episodes."""
    names = list(summary)
    fig, axes = plt.subplots(2, 3, figsize=(13, 7))
    x = np.arange(len(names))
    colors = plt.get_cmap("tab10")(np.arange(len(names)) % 10)
    for ax, (_key, per_key, stat, scale, label, yscale) in zip(axes.flat, BAR_PANELS, strict=True):
        vals, lo, hi = [], [], []
        for n in names:
            per = per_seed[n]
            v = np.array([float(p[per_key]) for p in per])
            w = np.array([float(p["n_steps"]) for p in per])
            val = stat(v, w)
            a, b = bootstrap_interval(v, stat, w)
            vals.append(val * scale)
            lo.append(max(0.0, val - a) * scale)
            hi.append(max(0.0, b - val) * scale)
        vals_a = np.array(vals)
        ax.bar(x, vals_a, color=colors, yerr=[lo, hi], capsize=3, ecolor="k", error_kw={"lw": 0.8})
        ax.set_xticks(x, names, rotation=35, ha="right", fontsize=8)
        ax.set_title(label, fontsize=9)
        if yscale == "log" and np.all(vals_a > 0):
            ax.set_yscale("log")
        elif yscale in ("log", "symlog"):
            pos = vals_a[vals_a > 0]
            ax.set_yscale("symlog", linthresh=float(pos.min()) if pos.size else 1e-6)
            ax.set_ylim(0, float(np.max(vals_a + np.array(hi))) * 2 if pos.size else 1)
        else:
            ax.set_ylim(0, 1.05)
        ax.grid(alpha=0.3, axis="y")
    fig.suptitle(
        f"{title}: mean over episodes (rmse_m, violation_fraction: all steps pooled); "
        "bars: 95 % bootstrap interval over episodes",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fault_small_multiples(
    records: dict[str, dict[str, Any]],
    onset_s: float,
    path: Path,
    *,
    before_s: float = 0.2,
    after_s: float = 0.8,
    title: str = "",
    ylim_kc: float = 3.0,
) -> Path:
    """Tracking error around one fault onset, one panel per method (shared axes, +-k_c band).

    Traces beyond +-``ylim_kc`` k_c are clipped at the axis (the panel says by how much);
    a method whose episode ended before the window says when.
    """
    names = list(records)
    ncols = min(4, len(names))
    nrows = int(np.ceil(len(names) / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.2 * ncols, 2.4 * nrows), sharex=True, sharey=True, squeeze=False)
    kc_mm = float(next(iter(records.values()))["k_c"]) * 1e3
    lim = ylim_kc * kc_mm
    for ax, name in zip(axes.flat, names, strict=False):
        rec = records[name]
        t = np.asarray(rec["t"])
        sel = (t >= onset_s - before_s) & (t <= onset_s + after_s)
        ax.axhspan(-kc_mm, kc_mm, color="tab:green", alpha=0.12, lw=0)
        ax.axhline(kc_mm, color="k", ls="--", lw=0.7)
        ax.axhline(-kc_mm, color="k", ls="--", lw=0.7)
        ax.axvline(0.0, color="tab:red", lw=0.8)
        active = (np.asarray(rec["fault_h"]) < 1.0) | (np.asarray(rec["fault_delta"]) != 0.0)
        if sel.any():
            e = np.asarray(rec["error"])[sel] * 1e3
            ax.plot(t[sel] - onset_s, np.clip(e, -lim, lim), lw=0.8, color="tab:blue")
            ax.fill_between(
                t[sel] - onset_s,
                0,
                1,
                where=active[sel],
                color="tab:red",
                alpha=0.07,
                transform=ax.get_xaxis_transform(),
                lw=0,
            )
            peak = float(np.max(np.abs(e)))
            note = f"max |e| {peak / kc_mm:.2f} k_c" + (" (clipped)" if peak > lim else "")
        else:
            note = ""
        if t[-1] < onset_s + after_s:
            note = f"{'terminated' if rec.get('terminated') else 'ended'} at t = {t[-1]:.2f} s"
        ax.text(0.02, 0.04, note, transform=ax.transAxes, fontsize=7)
        ax.set_title(name, fontsize=9)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(names) :]:
        ax.set_visible(False)
    axes[0, 0].set_ylim(-lim, lim)
    axes[0, 0].set_xlim(-before_s, after_s)
    for ax in axes[-1]:
        ax.set_xlabel("t - fault onset [s]")
    for ax in axes[:, 0]:
        ax.set_ylabel("e [mm]")
    fig.suptitle(
        f"{title}: tracking error around the fault onset at {onset_s:.3f} s "
        "(green: |e| < k_c; red shading: fault active)",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
