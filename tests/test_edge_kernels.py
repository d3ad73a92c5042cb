"""The edge hidden layer's two paths: the fused (compiled) kernel equals the eager one."""

from __future__ import annotations

import shutil

import pytest
import torch
import torch.nn.functional as F

from gftd_core.model import edge_kernels


def operands(windows: int = 2, samples: int = 3, n: int = 5, hid: int = 16) -> tuple[torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(0)
    edge_pre = 3 * torch.randn(windows, n, n, hid, generator=gen)
    return edge_pre, 3 * torch.randn(windows, samples, n, 1, hid, generator=gen)


def test_eager_path_is_mish_and_its_derivative() -> None:
    edge_pre, node_part = operands()
    phi, slope = edge_kernels.mish_with_slope(edge_pre, node_part, slope=True, fused=False)
    pre = (edge_pre[:, None] + node_part).requires_grad_(True)
    (grad,) = torch.autograd.grad(F.mish(pre).sum(), pre)
    torch.testing.assert_close(phi, F.mish(pre.detach()), rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(slope, grad, rtol=1e-5, atol=1e-6)


HAVE_COMPILER = shutil.which("g++") is not None or shutil.which("c++") is not None


@pytest.mark.skipif(not HAVE_COMPILER, reason="torch.compile on CPU needs a C++ compiler")
@pytest.mark.parametrize("slope", [True, False])
def test_fused_kernel_matches_eager_path(slope: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(edge_kernels, "_broken", [])
    edge_pre, node_part = operands()
    want = edge_kernels.mish_with_slope(edge_pre, node_part, slope=slope, fused=False)
    got = edge_kernels.mish_with_slope(edge_pre, node_part, slope=slope, fused=True)
    assert not edge_kernels._broken, "the fused kernel fell back to the eager path"
    torch.testing.assert_close(got[0], want[0], rtol=1e-5, atol=1e-6)
    assert (got[1] is None) == (not slope)
    if slope:
        torch.testing.assert_close(got[1], want[1], rtol=1e-5, atol=1e-6)


def test_failed_compilation_warns_once_and_falls_back(monkeypatch: pytest.MonkeyPatch) -> None:
    def broken(slope: bool) -> None:
        raise RuntimeError("no compiler\nlong log")

    monkeypatch.setattr(edge_kernels, "_compiled", broken)
    monkeypatch.setattr(edge_kernels, "_broken", [])
    edge_pre, node_part = operands()
    want = edge_kernels.mish_with_slope(edge_pre, node_part, slope=True, fused=False)
    with pytest.warns(RuntimeWarning, match=r"fused edge kernel failed to compile \(RuntimeError: no compiler\)"):
        got = edge_kernels.mish_with_slope(edge_pre, node_part, slope=True, fused=True)
    torch.testing.assert_close(got[0], want[0])
    assert not edge_kernels.fused_enabled(edge_kernels.FUSE_MIN_ELEMENTS)


def test_size_threshold_and_switch(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(edge_kernels, "_broken", [])
    monkeypatch.delenv(edge_kernels.COMPILE_ENV, raising=False)
    assert edge_kernels.fused_enabled(edge_kernels.FUSE_MIN_ELEMENTS)
    assert not edge_kernels.fused_enabled(edge_kernels.FUSE_MIN_ELEMENTS - 1)
    monkeypatch.setenv(edge_kernels.COMPILE_ENV, "0")
    assert not edge_kernels.fused_enabled(edge_kernels.FUSE_MIN_ELEMENTS)
