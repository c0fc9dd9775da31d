"""`max_relative_aggregate` equals the per-offset reference exactly, values and gradients."""

import itertools

import pytest
import torch

from t2r_plugin.models import max_relative_aggregate
from t2r_plugin.testing import max_relative_per_offset


def brute_force(x: torch.Tensor, k: int) -> torch.Tensor:
    """Cell by cell from the definition of the neighbourhood (independent of any shifting)."""
    b, c, h, w = x.shape
    out = torch.zeros_like(x)
    for i, j in itertools.product(range(h), range(w)):
        neigh = [((i - s) % h, j) for s in range(k, h, k)]
        neigh += [(i, (j - s) % w) for s in range(k, w, k)]
        best = torch.zeros(b, c, dtype=x.dtype)
        for a, bb in neigh:
            best = torch.maximum(best, x[:, :, i, j] - x[:, :, a, bb])
        out[:, :, i, j] = best
    return out


SMALL = list(itertools.product(range(1, 10), range(1, 10), [1, 2, 3]))


@pytest.mark.parametrize('dtype', [torch.float32, torch.float64])
def test_equals_per_offset_reference_on_all_small_shapes(dtype):
    for h, w, k in SMALL:
        x = torch.randn(2, 3, h, w, dtype=dtype)
        got = max_relative_aggregate(x, k)
        want = max_relative_per_offset(x, k)
        assert got.shape == x.shape and got.dtype == dtype
        assert torch.equal(got, want), (h, w, k)


def test_reference_matches_the_definition():
    # Guards the test's own reference: the shift loop is the neighbourhood definition.
    for h, w, k in [(5, 7, 2), (6, 4, 3), (3, 3, 1), (7, 5, 3)]:
        x = torch.randn(2, 2, h, w, dtype=torch.float64)
        assert torch.equal(max_relative_per_offset(x, k), brute_force(x, k))


@pytest.mark.parametrize('h,w,k', [(4, 4, 2), (5, 7, 2), (7, 5, 3), (6, 9, 3), (3, 8, 1)])
def test_gradients_equal_the_reference(h, w, k):
    x = torch.randn(3, 4, h, w, dtype=torch.float64, requires_grad=True)
    grad_out = torch.randn(3, 4, h, w, dtype=torch.float64)
    (g_ours,) = torch.autograd.grad(max_relative_aggregate(x, k), x, grad_out)
    (g_ref,) = torch.autograd.grad(max_relative_per_offset(x, k), x, grad_out)
    assert torch.allclose(g_ours, g_ref, rtol=0, atol=1e-12)


@pytest.mark.parametrize('h,w,k', [(4, 6, 2), (5, 5, 2), (5, 7, 3)])
def test_gradcheck(h, w, k):
    x = torch.randn(2, 2, h, w, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda t: max_relative_aggregate(t, k), (x,))


def test_bev_sized_shapes_and_batches():
    # The three T-RadarNet stage shapes (scaled down), odd sizes and batch 4.
    for shape in [(4, 2, 40, 40), (1, 4, 20, 20), (4, 3, 21, 17), (2, 2, 1, 9), (2, 2, 9, 1)]:
        x = torch.randn(*shape)
        for k in (1, 2, 3):
            assert torch.equal(max_relative_aggregate(x, k), max_relative_per_offset(x, k))


def test_batch_items_are_independent():
    x = torch.randn(4, 3, 11, 13)
    full = max_relative_aggregate(x, 2)
    for i in range(4):
        assert torch.equal(full[i : i + 1], max_relative_aggregate(x[i : i + 1], 2))


def test_non_contiguous_input():
    x = torch.randn(2, 12, 10, 3).permute(0, 3, 1, 2)  # (2, 3, 12, 10), non-contiguous
    assert not x.is_contiguous()
    assert torch.equal(max_relative_aggregate(x, 2), max_relative_per_offset(x, 2))


def test_no_pass_per_offset():
    # The per-offset loop records ~3 autograd nodes per offset, (H + W) / k offsets; ours
    # records a fixed set plus 3 per halving step (log2 of the class size, per axis).
    def num_nodes(n):
        x = torch.randn(1, 1, n, n, requires_grad=True)
        out = max_relative_aggregate(x, 2)  # kept: torch 2.1 frees a custom node with its output
        seen, stack = set(), [out.grad_fn]
        while stack:
            fn = stack.pop()
            if fn is None or fn in seen:
                continue
            seen.add(fn)
            stack.extend(f for f, _ in fn.next_functions)
        return len(seen)

    assert num_nodes(256) - num_nodes(16) <= 3 * 2 * 4  # 4 more halvings per axis
    assert num_nodes(255) == num_nodes(17)  # odd sizes: the prefix/suffix path, no loop


def test_bad_inputs():
    with pytest.raises(ValueError, match=r'\(B, C, H, W\)'):
        max_relative_aggregate(torch.randn(3, 4, 5))
    with pytest.raises(ValueError, match='k must be'):
        max_relative_aggregate(torch.randn(1, 1, 4, 4), 0)
    with pytest.raises(TypeError, match='floating-point'):
        max_relative_aggregate(torch.ones(1, 1, 4, 4, dtype=torch.long))


def test_ties_are_exact_and_the_gradient_stays_a_subgradient():
    # Integer features tie everywhere: values must still be identical; the gradient picks one
    # arg-min per tie (the reference splits it), so it keeps +g / -g pairs: zero sum per map.
    for h, w, k in [(8, 6, 2), (7, 9, 3), (6, 6, 1)]:
        x = torch.randint(0, 3, (2, 3, h, w)).double().requires_grad_(True)
        out = max_relative_aggregate(x, k)
        assert torch.equal(out, max_relative_per_offset(x, k))
        (grad,) = torch.autograd.grad(out.sum(), x)
        (ref,) = torch.autograd.grad(max_relative_per_offset(x, k).sum(), x)
        assert torch.allclose(grad.sum(dim=(2, 3)), torch.zeros(2, 3, dtype=grad.dtype))
        assert torch.allclose(ref.sum(dim=(2, 3)), grad.sum(dim=(2, 3)))


def test_without_autograd_and_on_the_fast_path():
    x = torch.randn(2, 4, 16, 12)
    with torch.no_grad():
        assert torch.equal(max_relative_aggregate(x, 2), max_relative_per_offset(x, 2))
    xg = x.clone().requires_grad_(True)
    assert torch.equal(max_relative_aggregate(xg, 2), max_relative_per_offset(x, 2))
