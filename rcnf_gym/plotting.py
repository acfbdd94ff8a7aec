"""What every plot of rcnf-gym shares: matplotlib without a display, and saving a figure.

>>> plt = pyplot()
>>> fig, ax = plt.subplots()
>>> import tempfile, pathlib
>>> save_figure(fig, pathlib.Path(tempfile.mkdtemp()) / "sub" / "plot.png").name
'plot.png'
"""

from __future__ import annotations

from pathlib import Path
from typing import Any


def pyplot() -> Any:
    """``matplotlib.pyplot`` on the Agg backend (files only, no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig: Any, out: str | Path, dpi: int = 110) -> Path:
    """Lay ``fig`` out tightly, write it to ``out`` (its folder made if needed), close it."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out
