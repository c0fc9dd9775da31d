"""Max-Relative graph aggregation on a BEV grid (the ``max_j (F_i - F_j)`` of GGF, eq. (3)).

The reference formulation (MRConv4d in the public T-RadarNet code) takes as neighbours of a
cell every cell reached by a circular shift of ``k, 2k, ..., m*k`` (``m*k < n``) along H and,
separately, along W, and loops over the offsets with one full-tensor shift each::

    out = x - x
    for s in range(k, H, k): out = max(out, x - roll(x, s, dim=H))
    for s in range(k, W, k): out = max(out, x - roll(x, s, dim=W))

That costs ``O(H*W*(H+W)/k)``. The same numbers come from ``O(H*W)`` work here:

1. ``max_j fl(x_i - x_j) = fl(x_i - min_j x_j)`` because rounding is monotone, so only the
   neighbourhood *minimum* is needed.
2. The ``0`` the reference starts from equals the self term ``x_i - x_i``, so the cell itself may
   join its neighbourhood without changing anything: ``out = relu(x - min_{N(i) + i} x)``.
3. ``roll(x, s)[i] = x[(i - s) mod n]``: along one axis the neighbours of ``i = r + q*k``
   (``r = i mod k``) are the ``m = (n-1)//k`` cells ``i - k, ..., i - m*k`` of the periodic
   extension. Those that do not wrap are the cells of the residue class ``r`` below ``i``
   (with ``i``: an inclusive prefix); those that wrap are the top ``m - q`` cells of the class
   ``c = (r + n) mod k`` (a suffix). When ``k`` divides ``n``, ``c = r`` and prefix plus suffix
   are the whole class, so one minimum per residue class is enough (the fast path, with a
   hand-written backward); otherwise a prefix ``cummin`` and a suffix ``cummin`` over the
   classes give it (still linear, plain autograd).

Gradients reach ``x_i`` and the arg-min neighbour exactly as in the reference (on ties any
valid subgradient is taken; the reference splits it).
"""

from __future__ import annotations

from typing import Optional

import torch
from torch import Tensor
from torch.autograd.function import once_differentiable


def _class_suffix_index(n: int, k: int, device: torch.device) -> Tensor:
    """Flat positions, in a (Q + 1, k) class table, of the wrap-around suffix of every cell.

    Cell ``i = r + q*k`` needs the minimum of the top ``m - q`` cells of class
    ``c = (r + n) mod k``, i.e. of the suffix that starts at class index
    ``q + Q_c - m`` (``Q_c`` = size of class ``c``). Row ``Q`` of the table is all ``+inf``
    (the empty suffix).

    Args:
        n: Axis length (``n > k``).
        k: Shift step.
        device: Device of the returned tensor.

    Returns:
        Long tensor (n,): ``(q + Q_c - m) * k + c`` for every axis cell ``i``.
    """
    m = (n - 1) // k
    i = torch.arange(n, device=device)
    r, q = i % k, i // k
    c = (r + n) % k
    class_size = torch.div(n - c + k - 1, k, rounding_mode='floor')
    return (q + class_size - m) * k + c


def _class_min(x: Tensor, dim: int, k: int) -> Tensor:
    """Minimum of every residue class mod ``k`` along ``dim`` (``k`` divides the axis length).

    Halves the axis while the number of class members is even (contiguous slices keep the
    residues when ``n / 2`` is a multiple of ``k``), which is faster than one strided ``amin``.

    Args:
        x: Tensor whose ``dim`` has length ``n = Q * k``.
        dim: Axis to reduce.
        k: Shift step.

    Returns:
        Tensor with ``dim`` of length ``k``: entry ``r`` is the minimum over ``x[r::k]``.
    """
    n = x.shape[dim]
    while (n // k) % 2 == 0:
        half = n // 2
        x = torch.minimum(x.narrow(dim, 0, half), x.narrow(dim, half, half))
        n = half
    return x.unflatten(dim, (n // k, k)).amin(dim=dim)


def _axis_min_with_self(x: Tensor, dim: int, k: int) -> Tensor:
    """Minimum over the circular-shift neighbours along ``dim`` and the cell itself.

    Args:
        x: Tensor of shape (B, C, H, W).
        dim: 2 (H) or 3 (W).
        k: Shift step; the axis must be longer than ``k``.

    Returns:
        Tensor of the shape of ``x``.
    """
    n = x.shape[dim]
    q_len = -(-n // k)
    if n % k == 0:
        # Residue classes are whole: the neighbourhood plus the cell is its class.
        cls_min = _class_min(x, dim, k).unsqueeze(dim)
        return cls_min.expand(*x.shape[:dim], q_len, k, *x.shape[dim + 1 :]).flatten(dim, dim + 1)
    # Class table (Q + 1, k) along `dim`: entry (q, r) is x[q*k + r], +inf past the end.
    pad_shape = list(x.shape)
    pad_shape[dim] = (q_len + 1) * k - n
    table = torch.cat([x, x.new_full(pad_shape, float('inf'))], dim=dim)
    table = table.unflatten(dim, (q_len + 1, k))
    prefix = torch.cummin(table, dim=dim).values.flatten(dim, dim + 1)
    suffix = torch.cummin(table.flip(dim), dim=dim).values.flip(dim).flatten(dim, dim + 1)
    prefix = prefix.narrow(dim, 0, n)
    idx = _class_suffix_index(n, k, x.device)
    # Advanced indexing (much faster than index_select on CPU for a middle dim).
    wrapped = suffix[:, :, idx] if dim == 2 else suffix[:, :, :, idx]
    return torch.minimum(prefix, wrapped)


class _WholeClassMaxRelative(torch.autograd.Function):
    """Fast path when ``k`` divides H and W: every residue class is whole.

    Forward: ``relu(x - min(class_min_H, class_min_W))`` in a 6-d view
    ``(B, C, H/k, k, W/k, k)`` (``h = qh*k + rh``, ``w = qw*k + rw``). Without gradients the
    class minima come from `_class_min` (halving); with gradients from ``min(dim)``, which also
    gives the arg-min of every class. Backward, by hand (autograd through the broadcast minima
    costs ~6x more): an output cell with a positive value sends ``+g`` to itself and ``-g`` to
    the arg-min of the class that gave its minimum, i.e. one masked sum per class scattered to
    that class's arg-min.
    """

    @staticmethod
    def forward(ctx, x: Tensor, k: int) -> Tensor:
        b, c, h, w = x.shape
        x6 = x.reshape(b, c, h // k, k, w // k, k)
        if ctx.needs_input_grad[0]:
            min_h, arg_h = x6.min(dim=2, keepdim=True)  # (B, C, 1, k, W/k, k)
            min_w, arg_w = x6.min(dim=4, keepdim=True)  # (B, C, H/k, k, 1, k)
        else:
            min_h = _class_min(x, 2, k).view(b, c, 1, k, w // k, k)
            min_w = _class_min(x, 3, k).view(b, c, h // k, k, 1, k)
        out = torch.relu_(x6 - torch.minimum(min_w.expand_as(x6), min_h))
        if ctx.needs_input_grad[0]:
            ctx.save_for_backward(out, min_h, min_w, arg_h, arg_w)
        return out.view(b, c, h, w)

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_out: Tensor):
        out, min_h, min_w, arg_h, arg_w = ctx.saved_tensors
        g = torch.where(out > 0, grad_out.reshape(out.shape), 0)
        g_h = g * (min_h <= min_w)  # cells whose minimum sits in their H class (H on ties)
        grad = g.scatter_add(2, arg_h, -g_h.sum(dim=2, keepdim=True))
        grad.scatter_add_(4, arg_w, -(g - g_h).sum(dim=4, keepdim=True))
        return grad.view(grad_out.shape), None


def max_relative_aggregate(x: Tensor, k: int = 2) -> Tensor:
    """Max-Relative aggregation ``max(0, max_j (x_i - x_j))`` over circular-shift neighbours.

    The neighbourhood of cell ``(h, w)`` is every cell reached by a circular shift of
    ``k, 2k, ...`` (``< H``) along H and of ``k, 2k, ...`` (``< W``) along W, as in the public
    T-RadarNet code. The result is exactly that per-offset formulation's (same floating-point
    numbers, finite inputs) for any shape, at a cost that grows with ``H * W`` only.

    Args:
        x: Feature map of shape (B, C, H, W), floating point.
        k: Shift step (the reference's ``K``), ``>= 1``.

    Returns:
        Tensor of shape (B, C, H, W), non-negative, same dtype and device as ``x``.
    """
    if not isinstance(x, Tensor) or x.dim() != 4:
        shape = tuple(x.shape) if isinstance(x, Tensor) else type(x).__name__
        raise ValueError(f'max_relative_aggregate expects a (B, C, H, W) tensor, got {shape}')
    if not isinstance(k, int) or isinstance(k, bool) or k < 1:
        raise ValueError(f'max_relative_aggregate: k must be an int >= 1, got {k!r}')
    if not x.is_floating_point():
        raise TypeError(f'max_relative_aggregate expects a floating-point tensor, got {x.dtype}')
    b, c, h, w = x.shape
    has_h, has_w = h > k, w > k
    if not has_h and not has_w:
        return x - x  # no neighbour at all: the reference's starting value
    if has_h and has_w and h % k == 0 and w % k == 0:
        return _WholeClassMaxRelative.apply(x, k)
    nmin: Optional[Tensor] = None
    if has_h:
        nmin = _axis_min_with_self(x, 2, k)
    if has_w:
        min_w = _axis_min_with_self(x, 3, k)
        nmin = min_w if nmin is None else torch.minimum(nmin, min_w)
    return torch.relu_(x - nmin)
