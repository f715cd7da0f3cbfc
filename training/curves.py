"""A training run's curves per epoch, as the researcher page's Retraining tab shows them and
`ganrrt train` writes them (``<db>-training/run-N-curves.png``): losses, D's accuracy (GAN-RTIRL),
homotopy rate and F_fd, with the epoch whose model was registered marked.

Drawn about as wide as the page's panel shows them (390 px), so one module serves both.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

METHOD_LABELS = {"gan-rtirl": "GAN-RTIRL", "nn-rtirl": "NN-RTIRL", "rtirl": "RTIRL"}
"""How the pages and pictures name each method."""


CURVE_COLOURS = {"train": "#1f6ec8", "test": "#dc7a1e", "gen": "#7828aa", "disc": "#3caa3c", "loss": "#7828aa",
                 "after": "#9ad29a"}


CURVE_FONT = 8.5
"""Points of the curves' text: the chart is drawn about as wide as the panel shows it (390 px),
so this is about 11 px on the screen (four panels side by side in two rows had 6-point
ticks, 7 px there)."""


def render_curves(run: dict, best_epoch: int | None = None) -> np.ndarray:
    """:func:`curves_figure` as an RGB uint8 image."""
    fig = curves_figure(run, best_epoch)
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()


def curves_figure(run: dict, best_epoch: int | None = None):
    """Panels one above the other, per epoch: losses, D's accuracy (GAN-RTIRL), homotopy rate (%)
    and F_fd (from 0), with the epoch whose model was registered (``best_epoch``) marked."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    log = run.get("log") or []
    method = run["method"]
    gan = method == "gan-rtirl"
    fig = Figure(figsize=(3.9, 7.6 if gan else 5.9), dpi=100)  # D's panel only where there is a D
    FigureCanvasAgg(fig)
    axes = list(fig.subplots(4 if gan else 3, 1, sharex=True))
    loss_ax, d_ax, h_ax, fd_ax = axes if gan else (axes[0], None, axes[1], axes[2])
    ep = [r["epoch"] for r in log]

    def series(ax, key, label, colour, style="-o", factor=1.0):
        ys = [r.get(key) for r in log]
        pts = [(x, factor * y) for x, y in zip(ep, ys) if isinstance(y, (int, float)) and np.isfinite(y)]
        if pts:
            ax.plot(*zip(*pts), style, color=colour, label=label, markersize=3, linewidth=1.4)
        return bool(pts)

    ax = loss_ax
    ax.set_title("loss", fontsize=CURVE_FONT)
    if method == "rtirl":
        series(ax, "loss", "|F_demo - F_plan| / 5", CURVE_COLOURS["loss"])
    else:
        series(ax, "gen/loss", "G" if method == "gan-rtirl" else "net", CURVE_COLOURS["gen"])
        series(ax, "disc/loss", "D", CURVE_COLOURS["disc"])

    if d_ax is not None:
        d_ax.set_title("D accuracy (%)", fontsize=CURVE_FONT)
        series(d_ax, "disc/acc", "fresh nodes", CURVE_COLOURS["disc"], factor=100.0)
        series(d_ax, "disc/acc_after", "after update", CURVE_COLOURS["after"], "--o", factor=100.0)
        d_ax.axhline(50.0, color="#999999", linewidth=0.8, linestyle=":")
        d_ax.set_ylim(0.0, 102.0)

    ax = h_ax
    ax.set_title("homotopy rate (%)", fontsize=CURVE_FONT)
    series(ax, "train_homotopy", "train", CURVE_COLOURS["train"], factor=100.0)
    series(ax, "test_homotopy", "test", CURVE_COLOURS["test"], factor=100.0)
    ax.set_ylim(-2.0, 102.0)

    ax = fd_ax
    ax.set_title("F_fd (from 0)", fontsize=CURVE_FONT)
    if series(ax, "train_fd", "train", CURVE_COLOURS["train"]) | series(ax, "test_fd", "test", CURVE_COLOURS["test"]):
        ax.set_ylim(0.0, 1.1 * ax.get_ylim()[1])  # from 0 (a change of 0.04 filled the panel), room on top
    ax.set_xlabel("epoch", fontsize=CURVE_FONT)

    for a in axes:
        a.tick_params(labelsize=CURVE_FONT - 0.5)
        a.xaxis.set_major_locator(MaxNLocator(integer=True))
        if ep:
            # a finished run's epochs are those it trained: one stopped early at 10 of 25 was drawn to 25
            last = max(ep) if run.get("status") == "finished" else max(max(ep), int(run.get("epochs") or 1))
            a.set_xlim(0.5, last + 0.5)
        if best_epoch is not None:
            a.axvline(best_epoch, color="#444444", linewidth=1.0, linestyle="--",
                      label="registered" if a is h_ax else None)
        handles, _ = a.get_legend_handles_labels()
        if handles:
            a.legend(fontsize=CURVE_FONT - 1, loc="best", frameon=False)
    if not log:
        # in the first panel: across the figure's middle it lay on a panel's title
        loss_ax.text(0.5, 0.5, "waiting for the first epoch", ha="center", va="center", fontsize=CURVE_FONT + 1,
                     color="#555555", transform=loss_ax.transAxes)
    title = f"run {run['id']}: {METHOD_LABELS.get(method, method)}, epoch {run['epoch']} of {run['epochs']}"
    if best_epoch is not None:
        title += f"\nits model is epoch {best_epoch}'s (dashed)"
    fig.suptitle(title, fontsize=CURVE_FONT + 0.5)
    fig.tight_layout(pad=0.6)
    return fig


def runs_folder(db) -> Path:
    """Where a database's training runs keep their files: ``<db>-training/`` beside it (the
    Retraining tab's process logs, the curves)."""
    from storage.store import folder_beside

    return folder_beside(db, "training")


def write_curves_png(run: dict, best_epoch: int | None, path) -> Path:
    """The curves of ``run`` as a PNG at ``path`` (its folder made)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = curves_figure(run, best_epoch)
    fig.savefig(path, dpi=fig.dpi)
    return path
