"""µ block structures: :class:`Block`, the thesis's :data:`RS_BLOCKS` and :data:`RP_BLOCKS`, parsing
MATLAB-style rows, and the index bookkeeping between ``M`` and AB13MD's padded square matrix.

Conventions in :mod:`fcsitl.analysis.mu` (a block ``Δ_i`` is ``rows × cols``; ``M`` is ``Σcols × Σrows``).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ...errors import FcsitlError


@dataclass(frozen=True)
class Block:
    """One uncertainty block ``Δ_i`` of size ``rows × cols``.

    ``kind`` is ``'real'`` (real scalar, 1×1), ``'complex'`` (complex scalar, 1×1) or
    ``'full'`` (full complex ``rows × cols``).
    """

    kind: str
    rows: int = 1
    cols: int = 1

    def __post_init__(self):
        if self.kind not in ("real", "complex", "full"):
            raise FcsitlError(f"block kind must be 'real', 'complex' or 'full', got {self.kind!r}")
        if self.rows < 1 or self.cols < 1:
            raise FcsitlError(f"block size must be positive, got {self.rows}x{self.cols}")
        if self.kind in ("real", "complex") and (self.rows, self.cols) != (1, 1):
            raise FcsitlError(
                f"{self.kind} scalar blocks are 1x1 (repeated scalars are not supported), got {self.rows}x{self.cols}"
            )


RS_BLOCKS = (Block("real"), Block("real"), Block("real"))
RP_BLOCKS = RS_BLOCKS + (Block("full", 1, 2),)


def parse_blocks(blocks) -> tuple[Block, ...]:
    """Accept :class:`Block` objects or MATLAB-style rows ``[-1, 0]``, ``[1, 0]``, ``[r, c]``."""
    out = []
    for b in blocks:
        if isinstance(b, Block):
            out.append(b)
            continue
        try:
            r, c = (int(x) for x in b)
        except (TypeError, ValueError):
            raise FcsitlError(f"cannot read block {b!r}: give a Block or a pair like [-1, 0], [1, 0], [1, 2]") from None
        if r == -1 and c == 0:
            out.append(Block("real"))
        elif r == 1 and c == 0:
            out.append(Block("complex"))
        elif r < -1 and c == 0:
            raise FcsitlError(f"repeated real scalar blocks ({b!r}) are not supported; list them as separate [-1, 0]")
        elif r > 0 and c > 0:
            out.append(Block("full", r, c))
        else:
            raise FcsitlError(f"cannot read block {b!r}: use [-1, 0] (real), [1, 0] (complex) or [r, c] with r, c > 0")
    if not out:
        raise FcsitlError("the block structure is empty")
    return tuple(out)


def complexified(blocks: Sequence[Block]) -> tuple[Block, ...]:
    """The structure with every real scalar block replaced by a complex scalar block.

    Complex µ of the result bounds the mixed µ of ``blocks`` from above (D-K's ``mode='complex'``,
    the thesis's ``dkit``).
    """
    return tuple(Block("complex") if b.kind == "real" else b for b in blocks)


def check_shape(M: np.ndarray, blocks: Sequence[Block]):
    nr = sum(b.cols for b in blocks)  # rows of M = inputs of Δ
    nc = sum(b.rows for b in blocks)
    if M.shape[-2:] != (nr, nc):
        raise FcsitlError(
            f"M is {M.shape[-2]}x{M.shape[-1]} but the block structure needs {nr}x{nc} "
            f"(rows = sum of block columns, columns = sum of block rows)"
        )


@dataclass(frozen=True)
class BlockLayout:
    """Index bookkeeping between the original M and AB13MD's padded square matrix."""

    row_idx: tuple  # per block, rows of M it reads (Δ inputs)
    col_idx: tuple  # per block, columns of M it feeds (Δ outputs)
    pad_start: tuple  # per block, start in the padded matrix
    pad_size: tuple
    n: int
    nblock: np.ndarray
    itype: np.ndarray
    prow: np.ndarray  # padded position of each row of M
    pcol: np.ndarray  # padded position of each column of M


@functools.lru_cache(maxsize=64)
def block_layout(blocks: tuple[Block, ...]) -> BlockLayout:
    row_idx, col_idx, pstart, psize = [], [], [], []
    r0 = c0 = p0 = 0
    nblock, itype = [], []
    prow: list[int] = []
    pcol: list[int] = []
    for b in blocks:
        row_idx.append(np.arange(r0, r0 + b.cols))
        col_idx.append(np.arange(c0, c0 + b.rows))
        s = max(b.rows, b.cols)
        pstart.append(p0)
        psize.append(s)
        nblock.append(s)
        itype.append(1 if b.kind == "real" else 2)
        prow.extend(range(p0, p0 + b.cols))
        pcol.extend(range(p0, p0 + b.rows))
        r0 += b.cols
        c0 += b.rows
        p0 += s
    return BlockLayout(
        tuple(row_idx),
        tuple(col_idx),
        tuple(pstart),
        tuple(psize),
        p0,
        np.array(nblock, dtype=int),
        np.array(itype, dtype=int),
        np.array(prow, dtype=int),
        np.array(pcol, dtype=int),
    )


def pad_square(M: np.ndarray, lay: BlockLayout) -> np.ndarray:
    """Square padded matrix with the same µ (zero rows/columns for non-square full blocks);
    ``M`` may be one matrix or a stack (…, Σcols, Σrows)."""
    Z = np.zeros(M.shape[:-2] + (lay.n, lay.n), dtype=complex)
    Z[..., lay.prow[:, None], lay.pcol[None, :]] = M
    return Z
