"""Pictures of a 2D morph with matplotlib: matches, overlaid frames, an animated GIF."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _closed(p: np.ndarray) -> np.ndarray:
    return np.vstack([p, p[:1]])


def _axes(plt, title: str):
    fig, ax = plt.subplots(figsize=(6, 6), dpi=100)
    ax.set_aspect("equal")
    ax.invert_yaxis()
    ax.set_title(title)
    return fig, ax


def draw_matches(source: np.ndarray, target: np.ndarray, target_index: np.ndarray, path: Path) -> None:
    """Both contours and a line per matched pair (as in the paper's figures 3, 5, 7)."""
    plt = _pyplot()
    m = target_index >= 0
    fig, ax = _axes(plt, f"modal matching: {int(m.sum())} of {len(source)} nodes matched")
    ax.plot(*_closed(source)[:, :2].T, "-o", color="tab:blue", ms=3, label="source (ED)")
    ax.plot(*_closed(target)[:, :2].T, "-o", color="tab:red", ms=3, label="target (ES)")
    for i in np.flatnonzero(m):
        j = target_index[i]
        ax.plot([source[i, 0], target[j, 0]], [source[i, 1], target[j, 1]], color="0.4", lw=0.7)
    ax.legend(loc="upper right")
    fig.savefig(path)
    plt.close(fig)


def draw_frames(frames: np.ndarray, target: np.ndarray, path: Path) -> None:
    """Every intermediate shape overlaid (as in the paper's figures 4, 6, 8)."""
    plt = _pyplot()
    fig, ax = _axes(plt, f"{len(frames)} shapes from source (blue) to target (red dashed)")
    colours = plt.cm.viridis(np.linspace(0, 1, len(frames)))
    for f, c in zip(frames, colours):
        ax.plot(*_closed(f)[:, :2].T, color=c, lw=1)
    ax.plot(*_closed(target)[:, :2].T, "--", color="tab:red", lw=1.5)
    fig.savefig(path)
    plt.close(fig)


def draw_gif(frames: np.ndarray, target: np.ndarray, times: np.ndarray, path: Path) -> None:
    """An animated GIF of the morph, one picture per frame, about 3 s whatever the frame count."""
    plt = _pyplot()
    from PIL import Image
    lo = np.minimum(frames.min(axis=(0, 1)), target.min(axis=0))[:2]
    hi = np.maximum(frames.max(axis=(0, 1)), target.max(axis=0))[:2]
    pad = 0.05 * (hi - lo).max()
    images = []
    for f, t in zip(frames, times):
        fig, ax = _axes(plt, f"t = {t:.1f}")
        ax.plot(*_closed(target)[:, :2].T, "--", color="tab:red", lw=1)
        ax.plot(*_closed(f)[:, :2].T, "-", color="tab:blue", lw=2)
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(hi[1] + pad, lo[1] - pad)
        fig.canvas.draw()
        images.append(Image.fromarray(np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy()))
        plt.close(fig)
    images[0].save(path, save_all=True, append_images=images[1:], duration=max(40, 3000 // len(images)), loop=0)
