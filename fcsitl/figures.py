"""What every figure of fcsitl does before it is saved (a function on a matplotlib Figure: it
imports nothing, and draws nothing itself)."""

from __future__ import annotations


def lay_out(fig) -> None:
    """``fig.tight_layout()``, then no layout engine left on ``fig``.

    ``tight_layout`` leaves a placeholder layout engine on the figure, and for a figure with a
    layout engine ``savefig`` draws the whole figure once more (without output) before drawing
    it; the saved image is the same bytes either way, at half the drawing time.
    """
    fig.tight_layout()
    fig.set_layout_engine(None)
