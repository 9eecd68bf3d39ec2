"""Plots in the control panel (uPlot, shipped with viser): harmonic spectrum per level, per-level residuals,
fit progress (D over iterations) and the DC history of this session.
"""

from __future__ import annotations

import threading

import numpy as np

from workbench.app.adapters import spectrum

_X_LINEAR = {"x": {"time": False}}
_PALETTE = ("#f0c419", "#e67e22", "#c0392b", "#8e44ad", "#2980b9", "#16a085", "#7f8c8d", "#2c3e50")


def _series(label: str, k: int, points_only: bool = False) -> dict:
    style = {"label": label, "stroke": _PALETTE[k % len(_PALETTE)], "width": 2}
    if points_only:
        style.update({"width": 1, "points": {"show": True, "size": 8}})
    return style


class Plots:
    """Owns the uPlot handles; each ``show_*`` replaces the data (and the plot when its series change)."""

    def __init__(self, gui, container):
        self.gui, self.container = gui, container
        self._lock = threading.Lock()
        self.handles: dict[str, object] = {}
        self.fit_points: list[tuple[float, float]] = []
        with container:
            self.note = gui.add_markdown("Open, scan or simulate a drape to see its plots.")

    def _replace(self, key: str, data: tuple, series: tuple, title: str, y_label: str, x_label: str) -> None:
        data = tuple(np.asarray(d, dtype=np.float64) for d in data)
        with self._lock:
            old = self.handles.get(key)
            if old is not None and len(old.series) == len(series):
                old.data = data
                return
            with self.container:
                handle = self.gui.add_uplot(
                    data, series, title=title, scales=_X_LINEAR, aspect=1.6,
                    axes=({"label": x_label}, {"label": y_label}),
                    order={"spectrum": 10, "residuals": 11, "fit": 12, "dc": 13}[key])
            self.handles[key] = handle
        if old is not None:
            old.remove()
        self.note.visible = False

    def show_spectrum(self, levels: list[dict]) -> None:
        """Amplitude sqrt(a_i^2 + b_i^2) (mm) of harmonics 1..n at each level."""
        amps = [spectrum(level["a"], level["b"]) * 1000.0 for level in levels]
        n = max((len(a) for a in amps), default=0)
        if n == 0:
            return
        x = np.arange(1, n + 1, dtype=float)
        ys = [np.pad(a, (0, n - len(a))) for a in amps]
        series = ({"label": "harmonic"},) + tuple(
            _series(f"z {level['z_m'] * 1000:.0f} mm", k) for k, level in enumerate(levels))
        self._replace("spectrum", (x, *ys), series, "Harmonic spectrum per level", "amplitude (mm)", "harmonic i")

    def show_residuals(self, residuals: dict) -> None:
        """RMS radial residual (mm) of the simulated drape against the measured one, per level."""
        levels = [lv for lv in residuals["levels"] if np.isfinite(lv["rms_mm"])]  # levels below the sim drape
        if not levels:
            return
        x = np.array([lv["z_m"] * 1000.0 for lv in levels])
        order = np.argsort(x)
        y = np.array([lv["rms_mm"] for lv in levels])
        self._replace("residuals", (x[order], y[order]), ({"label": "z (mm)"}, _series("rms residual", 2)),
                      "Residual per level (measured − simulated)", "rms (mm)", "level z (mm)")

    def reset_fit(self) -> None:
        self.fit_points = []

    def add_fit_point(self, iteration: float, d: float) -> None:
        """One more fit iteration: D (Eq. 9) over iterations."""
        self.fit_points.append((float(iteration), float(d)))
        pts = np.array(self.fit_points) if len(self.fit_points) > 1 else np.array(self.fit_points * 2)
        self._replace("fit", (pts[:, 0], pts[:, 1]), ({"label": "iteration"}, _series("D", 4)),
                      "Fit progress", "D", "iteration")

    def show_dc_history(self, history: list[tuple[str, float]]) -> None:
        """DC (%) of every drape measured or simulated in this session, in order."""
        if not history:
            return
        pts = [v for _, v in history]
        if len(pts) == 1:
            pts = pts * 2
        x = np.arange(1, len(pts) + 1, dtype=float)
        self._replace("dc", (x, np.array(pts)), ({"label": "#"}, _series("DC %", 1, points_only=True)),
                      "DC history", "DC (%)", "drape #")
