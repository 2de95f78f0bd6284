"""The fast backend's matrix products in the run's precision (:mod:`evo_ued.common.precision`).

In ``bf16`` a product rounds both operands to bfloat16, accumulates in float32 and rounds the result
to bfloat16, which is then held (and added to, and fed to the nonlinearities) in float32: the
semantics of a bf16 GEMM with float32 accumulation, as oneDNN runs it on a CPU with AVX512_BF16 or
AMX and as ``torch.autocast`` gives it. Where the CPU multiplies bf16 natively the product is torch's
bf16 kernel; elsewhere it is *emulated*: the operands are rounded to bf16 values held in float32 and
multiplied by the float32 kernel (a product of two bf16 values is exact in float32, so only the
order of the float32 sums differs), at float32's speed instead of the ~60x slower non-native bf16
kernel. Both give the numbers a native run gives (tests/test_precision.py), so a machine without
bf16 can still show what bf16 learns.

Weights are cast once per use (:meth:`Products.cast`), activations as they are made; the caller
passes cast operands to :meth:`Products.mm`.
"""

from __future__ import annotations

import torch


class Products:
    """Matrix products in one precision: ``fp32`` (plain float32), ``bf16`` on native hardware
    (``native=True``: operands are bf16 tensors) or emulated bf16 (operands are float32 tensors
    holding bf16 values)."""

    def __init__(self, precision: str = "fp32", native: bool = False) -> None:
        if precision not in ("fp32", "bf16"):
            raise ValueError(f"precision {precision!r} is not one of fp32, bf16")
        self.precision = precision
        self.native = bool(native) and precision == "bf16"
        self.bf16 = precision == "bf16"

    def __repr__(self) -> str:
        kind = "" if not self.bf16 else (", native" if self.native else ", emulated")
        return f"Products({self.precision}{kind})"

    def cast(self, t: torch.Tensor) -> torch.Tensor:
        """``t`` as an operand of this precision's products (the same tensor in fp32)."""
        if not self.bf16:
            return t
        low = t.to(torch.bfloat16)
        return low if self.native else low.float()

    def mm(self, a: torch.Tensor, b: torch.Tensor, out: torch.Tensor | None = None) -> torch.Tensor:
        """``a @ b`` of cast operands as a float32 tensor (written to ``out`` when given)."""
        if not self.bf16:
            return torch.mm(a, b, out=out)
        if self.native:
            r = torch.mm(a, b)
            return r.float() if out is None else out.copy_(r)
        r = torch.mm(a, b, out=out)
        return r.copy_(r.to(torch.bfloat16))

    def addmm(self, bias: torch.Tensor, a: torch.Tensor, b: torch.Tensor,
              out: torch.Tensor | None = None) -> torch.Tensor:
        """``bias + a @ b`` (float32 ``bias``; the product rounded as :meth:`mm`, the sum in float32)."""
        if not self.bf16:
            return torch.addmm(bias, a, b, out=out)
        r = self.mm(a, b, out=out)
        return r.add_(bias)

    def transposed(self, a: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
        """``d^T a`` computed as ``(a^T d)^T`` (MKL runs that orientation ~8 % faster in fp32)."""
        return self.mm(a.t(), d).t()


FP32 = Products("fp32")


class _Linear(torch.autograd.Function):
    """``bias + x @ w.T`` whose forward and backward products are the given precision's."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, w: torch.Tensor, bias: torch.Tensor, products: Products) -> torch.Tensor:
        xc, wc = products.cast(x), products.cast(w)
        ctx.save_for_backward(xc, wc)
        ctx.products = products
        return products.addmm(bias, xc, wc.t())

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        xc, wc = ctx.saved_tensors
        p: Products = ctx.products
        need = ctx.needs_input_grad
        gc = p.cast(grad.contiguous()) if need[0] or need[1] else None
        dx = p.mm(gc, wc) if need[0] else None
        dw = p.transposed(xc, gc) if need[1] else None
        db = grad.sum(0) if need[2] else None
        return dx, dw, db, None


def linear(x: torch.Tensor, w: torch.Tensor, bias: torch.Tensor, products: Products) -> torch.Tensor:
    """``bias + x @ w.T`` for 2-D ``x``, differentiable, in ``products``' precision (plain
    ``torch.addmm`` in fp32)."""
    if not products.bf16:
        return torch.addmm(bias, x, w.t())
    return _Linear.apply(x, w, bias, products)
