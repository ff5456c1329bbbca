r"""Move blocking: the control horizon given as block lengths (MATLAB's ``ControlHorizon``).

``Nu = [L_0, L_1, ..., L_{B-1}]`` splits the prediction horizon into ``B`` blocks; the
input may change only at the start of a block and is held within it.  The plan has one
entry per block and input (``nv = B nu``):

* **incremental** form: ``v_b = du`` at the block's first sample ``s_b = L_0 + ... +
  L_{b-1}``; every other increment of the horizon is zero;
* **positional** form: ``v_b = u`` held over the block's samples ``s_b .. s_b + L_b - 1``.

Blocks that sum to less than ``N`` are completed as MATLAB does: the last block extends
to ``N``.  An integer ``Nu`` keeps its meaning (``Nu`` free moves, ``du = 0`` after
them): it is the blocks ``[1] * Nu``, whose last block extends to ``N``.  The blocks are
kept normalised, summing to ``N``.

Limits over the whole horizon
-----------------------------
The controller's limit rows are over the ``B`` entries of the plan (``Problem``): ``du``
limits on each block's move and ``u`` limits on each block's amplitude.  They are exactly
the limits on every sample of the horizon: within a block ``du = 0`` (inside any
``du_min <= 0 <= du_max``, which :class:`~ofmpc.Limits` requires) and ``u`` equals the
block's amplitude.  ``Qu`` weighs each block's move (incremental: the cost of the
per-sample increments, which are zero elsewhere; positional: each amplitude once).

Shifted plans
-------------
The warm start and the fallback use the previous plan shifted by one sample.  With blocks
that is (:func:`shift`): expand the plan to the per-sample inputs, shift them by one
sample (the last sample held), and give each block the input the shifted trajectory has
at the block's *last* sample.  Each new block ``b`` then holds exactly one of the old
moves, the move of old block ``b + 1`` (the old block starts move one sample earlier and
so fall on the new blocks' last samples), and the last block holds: the shifted plan is
the old one shifted by one *block*, so its moves and amplitudes are among the old plan's
and meet the same ``du`` and ``u`` limits.  With ``L_0 = 1`` (``[1, 1, 2, 4, ...]``,
integer ``Nu``) the first move is the old plan's move at ``k + 1``; with ``L_0 > 1`` it
comes ``L_0 - 1`` samples earlier than the old plan had it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ._validation import positive_int
from .exceptions import ConfigurationError, DimensionError

__all__ = ["expand", "expansion", "resolve", "shift", "starts"]


def resolve(Nu: Any, N: int) -> tuple[int, ...]:
    """The block lengths of a control horizon ``Nu`` over ``N`` samples, summing to ``N``.

    Parameters
    ----------
    Nu
        ``None`` (``N`` free moves), an integer ``1 <= Nu <= N`` (``Nu`` free moves, then
        held) or a sequence of positive integer block lengths summing to at most ``N``.
    N
        The prediction horizon (a positive integer, validated by the caller).

    Returns
    -------
    tuple of int
        The block lengths; the last one extended so that they sum to ``N``.

    Raises
    ------
    ConfigurationError
        For anything else, naming ``Nu``.
    """
    if Nu is None:
        return (1,) * N
    if _is_int(Nu):
        Nu = positive_int(Nu, "Nu")
        if Nu > N:
            raise ConfigurationError(f"Nu: expected 1 <= Nu <= N = {N}, found {Nu}")
        return (1,) * (int(Nu) - 1) + (N - int(Nu) + 1,)
    if isinstance(Nu, (str, bytes)) or not isinstance(Nu, (Sequence, np.ndarray)):
        raise ConfigurationError(
            f"Nu: expected an integer or a sequence of block lengths, found {Nu!r}"
        )
    if isinstance(Nu, np.ndarray) and Nu.ndim != 1:
        raise ConfigurationError(
            f"Nu: expected a 1-D sequence of block lengths, found an array of shape {Nu.shape}"
        )
    blocks = Nu.tolist() if isinstance(Nu, np.ndarray) else list(Nu)
    if not blocks:
        raise ConfigurationError("Nu: expected at least one block length, found an empty sequence")
    bad = [b for b in blocks if not _is_int(b) or b < 1]
    if bad:
        raise ConfigurationError(
            f"Nu: expected block lengths that are positive integers, found {bad[0]!r} in {Nu!r}"
        )
    lengths = [int(b) for b in blocks]
    if sum(lengths) > N:
        raise ConfigurationError(
            f"Nu: the blocks {lengths} sum to {sum(lengths)}; expected at most N = {N}"
        )
    lengths[-1] += N - sum(lengths)
    return tuple(lengths)


def _is_int(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def starts(blocks: Sequence[int]) -> np.ndarray:
    """The first sample (from 0) of each block."""
    return np.concatenate([[0], np.cumsum(blocks[:-1])]).astype(int)


def expansion(blocks: Sequence[int], nu: int, form: str = "incremental") -> np.ndarray:
    """The matrix ``E`` (``N nu x B nu``) with per-sample plan ``= E v``.

    Incremental form: ``du_{k+j} = v_b`` for ``j = s_b``, zero elsewhere; positional form:
    ``u_{k+j} = v_b`` for every ``j`` of block ``b``.
    """
    N, nb = int(sum(blocks)), len(blocks)
    E = np.zeros((N, nb))
    if form == "incremental":
        E[starts(blocks), np.arange(nb)] = 1.0
    else:
        E[np.arange(N), np.repeat(np.arange(nb), blocks)] = 1.0
    return np.kron(E, np.eye(nu))


def expand(v: Any, blocks: Sequence[int], nu: int, form: str = "incremental") -> np.ndarray:
    """The per-sample plan ``(N, nu)`` of a blocked plan ``v`` (``(B nu,)`` or ``(B, nu)``).

    Incremental form: the moves ``du_{k} .. du_{k+N-1}`` (the block moves at the block
    starts, zeros elsewhere); positional form: the amplitudes ``u_k .. u_{k+N-1}``.
    """
    plan = _plan(v, blocks, nu)
    if form == "incremental":
        out = np.zeros((int(sum(blocks)), nu))
        out[starts(blocks)] = plan
        return out
    return np.repeat(plan, blocks, axis=0)


def shift(v: Any, blocks: Sequence[int], nu: int, form: str = "incremental") -> np.ndarray:
    """The plan ``v`` shifted by one sample, in blocked coordinates (see the module docstring).

    Per-sample inputs shifted by one sample, each block given the shifted input at its
    last sample: the block moves (incremental) or amplitudes (positional) shifted by one
    block, the last block a zero move / the held amplitude.  For ``blocks = [1] * N``
    this is the shift by one move.  Same shape as ``v``.
    """
    nv = len(blocks) * nu
    flat = v if type(v) is np.ndarray and v.shape == (nv,) else None  # the controller's
    arr = np.asarray(v, dtype=float) if flat is None else flat
    if flat is None:
        flat = _plan(arr, blocks, nu).reshape(nv)
    out = np.empty(nv)
    out[:-nu] = flat[nu:]
    out[-nu:] = 0.0 if form == "incremental" else flat[-nu:]
    return out if arr.ndim == 1 else out.reshape(arr.shape)


def _plan(v: Any, blocks: Sequence[int], nu: int) -> np.ndarray:
    arr = np.asarray(v, dtype=float)
    nb = len(blocks)
    if arr.size != nb * nu or arr.ndim not in (1, 2) or (arr.ndim == 2 and arr.shape != (nb, nu)):
        raise DimensionError(
            f"v: expected a plan of shape ({nb * nu},) or ({nb}, {nu}), found {arr.shape}"
        )
    return arr.reshape(nb, nu)
