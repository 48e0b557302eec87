"""Figures a person would rather look at than read (matplotlib, Agg backend)."""

from __future__ import annotations

import io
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


def game_axes(ax, polygon) -> None:
    """``ax`` as the unit square with the polygon's outline: equal aspect, no ticks."""
    draw_polygon(ax, polygon)
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def show_image(ax, image: np.ndarray, **kwargs):
    """Show an (R, R) raster with row 0 at the bottom (rows follow y) over the unit square;
    returns the ``AxesImage`` (its ``set_data`` redraws it)."""
    shown = ax.imshow(image, origin="lower", extent=(0, 1, 0, 1), interpolation="nearest", **kwargs)
    ax.set_xticks([])
    ax.set_yticks([])
    return shown


def image_channels_figure(polygon, positions: dict, images: dict, path: str | Path, title: str = "") -> Path:
    """The paper's Fig. 3: for each player, the game and its three image channels.

    ``positions``: player -> (x, y); ``images``: player -> ``(3, R, R)`` array.
    """
    players = list(images)
    fig, axes = plt.subplots(len(players), 4, figsize=(12, 3.1 * len(players)), squeeze=False)
    for row, player in enumerate(players):
        ax = axes[row, 0]
        game_axes(ax, polygon)
        for other, (x, y) in positions.items():
            marker = "o" if other == "pursuer" else "x"
            ax.plot(x, y, marker, color=PLAYER_COLOURS[other], markersize=8, label=other)
        ax.set_title(f"{player}'s view of the game" if row else "game", fontsize=9)
        if row == 0:
            ax.legend(loc="lower right", fontsize=7)
        for c in range(3):
            show_image(axes[row, c + 1], images[player][c], cmap="gray", vmin=0, vmax=1)
            axes[row, c + 1].set_title(f"{player}: {CHANNEL_NAMES[c]}", fontsize=9)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def _draw_trajectories(ax, polygon, positions: np.ndarray, upto: int) -> None:
    """Polygon, both trajectories up to step ``upto`` (pursuer circles, evader crosses)."""
    game_axes(ax, polygon)
    path = positions[: upto + 1]
    ax.plot(path[:, 0, 0], path[:, 0, 1], "-", color=PLAYER_COLOURS["pursuer"], linewidth=0.8, alpha=0.6)
    ax.scatter(path[:, 0, 0], path[:, 0, 1], c=np.arange(len(path)), cmap="autumn", s=6, zorder=3)
    ax.plot(path[:, 1, 0], path[:, 1, 1], "-", color=PLAYER_COLOURS["evader"], linewidth=0.8, alpha=0.6)
    ax.plot(path[-1, 0, 0], path[-1, 0, 1], "o", color=PLAYER_COLOURS["pursuer"], markersize=7)
    ax.plot(path[-1, 1, 0], path[-1, 1, 1], "x", color=PLAYER_COLOURS["evader"], markersize=8, mew=2)


def episode_strip(recording, path: str | Path, n_snapshots: int = 5, title: str = "") -> Path:
    """The paper's Fig. 5: snapshots of the game (trajectories so far) at several time
    steps, the pursuer's three image channels underneath each."""
    positions = np.asarray(recording.positions)
    n_frames = len(positions)
    times = np.unique(np.linspace(0, n_frames - 1, n_snapshots).round().astype(int))
    fig, axes = plt.subplots(4, len(times), figsize=(2.4 * len(times), 9.4), squeeze=False)
    for col, t in enumerate(times):
        _draw_trajectories(axes[0, col], recording.polygon, positions, t)
        axes[0, col].set_title(f"t = {t}", fontsize=9)
        for c in range(3):
            show_image(axes[c + 1, col], recording.pursuer_pixels[t][c], cmap="gray", vmin=0, vmax=1)
            if col == 0:
                axes[c + 1, col].set_ylabel(CHANNEL_NAMES[c], fontsize=8)
    outcome = "captured" if recording.captured else "timeout"
    fig.suptitle(title or f"episode {recording.episode} ({outcome}); pursuer's images below")
    fig.tight_layout()
    return _save(fig, path, palette=True)  # one per recorded evaluation, committed in results/


def episode_frames(recording, belief: np.ndarray | None = None, title: str = "", every: int = 1) -> list[np.ndarray]:
    """One RGB frame ``(H, W, 3)`` uint8 every ``every`` steps of a recorded game (and its
    last step): the game on the left
    (both trajectories so far), the pursuer's contaminated channel beside it and, given
    ``belief`` ``(T, R, R)`` (the belief a PEBS pursuer rendered on each recorded state), that
    belief on the right. The figure is drawn once and its artists updated per frame."""
    positions = np.asarray(recording.positions)
    panels = 2 if belief is None else 3
    fig, axes = plt.subplots(1, panels, figsize=(3.2 * panels, 3.3 + 0.25 * bool(title)))
    game = axes[0]
    game_axes(game, recording.polygon)
    paths, heads = {}, {}
    for k, (agent, marker) in enumerate((("pursuer", "o"), ("evader", "x"))):
        colour = PLAYER_COLOURS[agent]
        (paths[k],) = game.plot([], [], "-", color=colour, linewidth=0.8, alpha=0.6)
        (heads[k],) = game.plot([], [], marker, color=colour, markersize=7, mew=2, label=agent)
    game.legend(loc="lower right", fontsize=7)
    clock = game.set_title("", fontsize=9)
    truth = show_image(axes[1], recording.pursuer_pixels[0][2], cmap="gray", vmin=0, vmax=1)
    axes[1].set_title("true contaminated region", fontsize=9)
    rendered = None
    if belief is not None:
        rendered = show_image(axes[2], belief[0], cmap="magma", vmin=0, vmax=1)
        axes[2].set_title("pursuer's rendered belief", fontsize=9)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    moving = [*paths.values(), *heads.values(), clock, truth] + ([rendered] if rendered is not None else [])
    for artist in moving:
        artist.set_animated(True)
    # blitting: the still parts are drawn once, each frame redraws only what moves
    fig.canvas.draw()
    background = fig.canvas.copy_from_bbox(fig.bbox)
    frames = []
    for t in sorted({*range(0, len(positions), every), len(positions) - 1}):
        for k in paths:
            paths[k].set_data(positions[: t + 1, k, 0], positions[: t + 1, k, 1])
            heads[k].set_data(positions[t : t + 1, k, 0], positions[t : t + 1, k, 1])
        clock.set_text(f"t = {t}")
        truth.set_data(recording.pursuer_pixels[t][2])
        if rendered is not None:
            rendered.set_data(belief[t])
        fig.canvas.restore_region(background)
        for artist in moving:
            fig.draw_artist(artist)
        frames.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    plt.close(fig)
    return frames


def write_gif(frames: list[np.ndarray], path: str | Path, fps: int = 8) -> Path:
    """An animated GIF (looping) of equally sized RGB frames, written atomically."""
    import imageio.v2 as imageio

    from pebs.io import atomic_write

    return atomic_write(path, lambda tmp: imageio.mimsave(tmp, frames, format="GIF", duration=1.0 / fps, loop=0))


def episode_gif(recording, path: str | Path, fps: int = 8, belief: np.ndarray | None = None) -> Path:
    """Animated GIF of a recorded game (:func:`episode_frames`)."""
    return write_gif(episode_frames(recording, belief), path, fps)


def palette_png(data: bytes) -> bytes:
    """The PNG ``data`` re-encoded with 256 colours: a recorded game's strip (lines, flat
    fills, the grey image channels) 56 % smaller and looking the same, a figure of curves
    66 % smaller."""
    from PIL import Image  # matplotlib's dependency

    out = io.BytesIO()
    Image.open(io.BytesIO(data)).convert("RGB").quantize(256).save(out, "PNG", optimize=True)
    return out.getvalue()


def _save(fig, path: str | Path, palette: bool = False) -> Path:
    """``fig`` as a PNG at ``path`` (``palette``: with 256 colours, :func:`palette_png`)."""
    from pebs.io import atomic_write

    def write(tmp: str) -> None:
        if not palette:
            fig.savefig(tmp, format="png", dpi=100)
            return
        buffer = io.BytesIO()
        fig.savefig(buffer, format="png", dpi=100)
        Path(tmp).write_bytes(palette_png(buffer.getvalue()))

    path = atomic_write(path, write)
    plt.close(fig)
    return path


def learning_curves(history: list[dict], path: str | Path) -> Path:
    """The paper's Fig. 4: both players' average returns over training (plus SR, belief IoU)."""
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    steps = np.array([h["env_steps"] for h in history], dtype=float)

    def series(key):
        values = np.array([h.get(key, np.nan) for h in history], dtype=float)
        keep = np.isfinite(values)
        return steps[keep], values[keep]

    for agent in ("pursuer", "evader"):
        x, y = series(f"{agent}/average_return")
        axes[0].plot(x, y, color=PLAYER_COLOURS[agent], label=agent)
        x, y = series(f"{agent}/average_return_vs_expert")
        if len(x):  # train.expert_share > 0: its games against the scripted expert
            axes[0].plot(x, y, ":", color=PLAYER_COLOURS[agent], label=f"{agent} vs expert")
        x, y = series(f"{agent}/belief_iou")
        axes[2].plot(x, y, color=PLAYER_COLOURS[agent], label=agent)
    axes[0].set_title("average return per episode")
    x, y = series("eval/success_rate")
    axes[1].plot(x, y, "o-", color="black", label="SR (learned vs learned)")
    x, y = series("eval/capture_time")
    axes[1].plot(x, y, "s--", color="grey", label="CT")
    axes[1].set_ylim(0, 1)
    axes[1].set_title("periodic evaluation, test polygons")
    axes[2].set_ylim(0, 1)
    axes[2].set_title("belief IoU (training batches)")
    x, y = series("curriculum/n_reflex")
    for ax in axes:
        ax.set_xlabel("env-steps")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    if len(x):
        twin = axes[0].twinx()
        twin.step(x, y, where="post", color="green", alpha=0.3)
        twin.set_ylabel("reflex vertices (curriculum)", color="green")
    fig.tight_layout()
    return _save(fig, path)


def belief_figure(pixels: np.ndarray, rendered: np.ndarray, path: str | Path, title: str = "") -> Path:
    """Rendered belief next to the true contaminated region for a few states.

    ``pixels``: ``(K, 3, R, R)``; ``rendered``: ``(K, R, R)`` in [0, 1].
    """
    k = min(len(pixels), 6)
    fig, axes = plt.subplots(3, k, figsize=(2.2 * k, 6.8), squeeze=False)
    for col in range(k):
        show_image(axes[0, col], pixels[col, 0] * 0.3 + pixels[col, 2] * 0.7, cmap="gray", vmin=0, vmax=1)
        show_image(axes[1, col], rendered[col], cmap="magma", vmin=0, vmax=1)
        show_image(
            axes[2, col], (rendered[col] > 0.5).astype(float) - pixels[col, 2] * 0.5, cmap="coolwarm", vmin=-0.5, vmax=1
        )
    axes[0, 0].set_ylabel("true region I(C)")
    axes[1, 0].set_ylabel("rendered belief")
    axes[2, 0].set_ylabel("belief > 0.5 vs true")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)
