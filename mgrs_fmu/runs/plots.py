"""What every plot of the command line shares: labelled axes in SI units, a grid, the legend,
one PNG at 120 dpi (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path

__all__ = ["save_figure"]


def save_figure(fig, ax, path: str | Path, xlabel: str, ylabel: str, *, ncol: int = 1) -> Path:
    """Label ``ax``, grid it, add the legend, write ``fig`` to ``path`` and close it."""
    import matplotlib.pyplot as plt

    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, ncol=ncol)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)
