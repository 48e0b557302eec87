"""Figures a person would rather look at than read (matplotlib, Agg backend)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

CHANNEL_NAMES = ("free space I(W)", "self I(p)", "contaminated I(C)")
PLAYER_COLOURS = {"pursuer": "tab:red", "evader": "tab:blue"}


def draw_polygon(ax, polygon, **kwargs) -> None:
    """Outline of a shapely polygon in unit-square coordinates."""
    xs, ys = polygon.exterior.xy
    ax.plot(xs, ys, color=kwargs.pop("color", "black"), linewidth=kwargs.pop("linewidth", 1.0), **kwargs)


def show_image(ax, image: np.ndarray, **kwargs) -> None:
    """Show an (R, R) raster with row 0 at the bottom (rows follow y) over the unit square."""
    ax.imshow(image, origin="lower", extent=(0, 1, 0, 1), interpolation="nearest", **kwargs)
    ax.set_xticks([])
    ax.set_yticks([])


def image_channels_figure(polygon, positions: dict, images: dict, path: str | Path, title: str = "") -> Path:
    """The paper's Fig. 3: for each player, the game and its three image channels.

    ``positions``: player -> (x, y); ``images``: player -> ``(3, R, R)`` array.
    """
    players = list(images)
    fig, axes = plt.subplots(len(players), 4, figsize=(12, 3.1 * len(players)), squeeze=False)
    for row, player in enumerate(players):
        ax = axes[row, 0]
        draw_polygon(ax, polygon)
        for other, (x, y) in positions.items():
            marker = "o" if other == "pursuer" else "x"
            ax.plot(x, y, marker, color=PLAYER_COLOURS[other], markersize=8, label=other)
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(f"{player}'s view of the game" if row else "game", fontsize=9)
        if row == 0:
            ax.legend(loc="lower right", fontsize=7)
        for c in range(3):
            show_image(axes[row, c + 1], images[player][c], cmap="gray", vmin=0, vmax=1)
            axes[row, c + 1].set_title(f"{player}: {CHANNEL_NAMES[c]}", fontsize=9)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
