"""Reference implementations and checks: slow, obviously correct definitions to test against.

:func:`max_relative_per_offset` (GGF's Max-Relative aggregation by its definition),
:func:`single_thread` and :func:`assert_same_detections`.
"""

from __future__ import annotations

import contextlib
from typing import TYPE_CHECKING, Any, Iterator

if TYPE_CHECKING:  # pragma: no cover
    import torch


# --------------------------------------------------------------------------------------------
# references and checks


def max_relative_per_offset(x: 'torch.Tensor', k: int) -> 'torch.Tensor':
    """Max-Relative aggregation by its definition: one full-tensor circular shift per offset.

    ``out_i = max(0, max_j (x_i - x_j))`` over the cells ``j`` reached by circular shifts of
    ``k, 2k, ...`` along H and along W, as the public T-RadarNet code computes it:
    ``O(H * W * (H + W) / k)`` time, ~3 autograd nodes per offset. The reference that
    :func:`t2r_plugin.models.max_relative_aggregate` is tested and benchmarked against.

    Args:
        x: Features (B, C, H, W).
        k: Offset step (>= 1).

    Returns:
        (B, C, H, W), the dtype of ``x``.
    """
    import torch

    _, _, h, w = x.shape
    out = x - x
    for s in range(k, h, k):
        out = torch.max(out, x - torch.cat([x[:, :, -s:, :], x[:, :, :-s, :]], dim=2))
    for s in range(k, w, k):
        out = torch.max(out, x - torch.cat([x[:, :, :, -s:], x[:, :, :, :-s]], dim=3))
    return out


@contextlib.contextmanager
def single_thread() -> Iterator[None]:
    """One torch intra-op thread inside the block.

    On shared two-core machines two OpenMP threads per process contend with the other
    processes and spin-wait (a small detector training step measured 23 s with two threads
    and 2.3 s with one); and runs compared with each other, or with subprocesses started
    with one thread, must round their sums alike.
    """
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def assert_same_detections(
    got: Any, want: Any, score_atol: float = 1e-5, box_rtol: float = 1e-4, box_atol: float = 1e-4
) -> None:
    """Assert that two ``pred_instances_3d`` hold the same detections, in any order.

    A batched and a single convolution differ by float rounding, which may swap detections
    of (nearly) equal scores; each detection of ``got`` is matched one to one with an unused
    detection of ``want`` of the same label, score and box.
    """
    import torch

    assert len(got.scores_3d) == len(want.scores_3d)
    boxes_w = want.bboxes_3d.tensor
    free = torch.ones(len(want.scores_3d), dtype=torch.bool)
    for label, score, box in zip(got.labels_3d, got.scores_3d, got.bboxes_3d.tensor):
        close = (box - boxes_w).abs() <= box_atol + box_rtol * boxes_w.abs()
        match = (
            free
            & (want.labels_3d == label)
            & ((want.scores_3d - score).abs() <= score_atol)
            & close.all(dim=1)
        )
        assert match.any(), f'no match for label {int(label)} score {float(score):.6f} {box}'
        free[int(match.nonzero()[0])] = False
