"""The matrix products of one student update, each timed alone at its own shape: a lower bound.

One ACCEL update at the paper's settings runs a fixed list of matrix products (below, with their
counts); everything else (nonlinearities, the conv, Adam, the environment, Python) comes on top.
Each product is timed in isolation with ``torch.mm`` at the given thread count (median of
``--repeats`` loops, operands hot in cache, which is the best case for the 32-row products), and the
sum is printed: no implementation on this BLAS can run an update faster than that.

    python bench/gemm_bound.py [--threads 2 1] [--rollouts-per-update 2.25] [--repeats 7]
                               [--dtype fp32 bf16] [--setting maze|lava]

``--dtype bf16`` times the products that ``--precision bf16`` moves to bf16 (the LSTM's: acting's
gates, the input projection, the recurrent products and the three weight/input gradients) with
bf16 operands, the rest in fp32 as the student computes them; with both dtypes it prints the
bf16 bound as a ratio of the fp32 one, from the same run. Where the CPU has no native bf16
(``evo_ued.common.precision.native_bf16``) torch's bf16 kernel is a slow fallback, and the line
says so: the student emulates bf16 there instead (at fp32's speed). ``--setting lava`` takes the
lava student's shapes (centred 13 x 13 view: 1,936 conv features + 5, the conv not dense).

Counts follow evo-ued's update: acting (per env step, 32 envs: the dense view conv, the gates on
``[conv, h]``, the two fused heads), PPO's epochs (input projection and the recurrent forward in all
but the first epoch, whose forward is the acting pass's; the recurrent backward, dX, dW_ih, dW_hh
and the heads in every epoch).
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch


# The products --precision bf16 computes in bf16 (evo_ued.student.products); the rest stay fp32.
BF16_PRODUCTS = frozenset({"act: gates [conv, h] x W", "ppo: input projection", "ppo: recurrent forward",
                           "ppo: recurrent backward", "ppo: dX = dG W_ih", "ppo: dW_ih = x^T dG",
                           "ppo: dW_hh = h^T dG"})


def products(T: int, N: int, H: int, I: int, conv_in: int | None, epochs: int,
             rollouts: float) -> list[tuple[str, tuple[int, int, int], float]]:
    """(name, (M, K, N) of an M x K by K x N product, count per update); ``conv_in`` None: the conv
    is not a dense matrix (the lava view) and is left out."""
    G = 4 * H
    TN = T * N
    acts = T * rollouts
    conv = [("act: view conv", (N, conv_in, I - 5), acts)] if conv_in else []
    return conv + [
        ("act: gates [conv, h] x W", (N, I - 5 + H, G), acts),
        ("act: heads hidden", (N, H, 64), acts),
        ("act: heads out", (N, 64, 8), acts),
        ("ppo: input projection", (TN, I, G), epochs - 1),
        ("ppo: recurrent forward", (N, H, G), (T - 1) * (epochs - 1)),
        ("ppo: recurrent backward", (N, G, H), (T - 1) * epochs),
        ("ppo: dX = dG W_ih", (TN, G, I), epochs),
        ("ppo: dW_ih = x^T dG", (I, TN, G), epochs),
        ("ppo: dW_hh = h^T dG", (H, TN, G), epochs),
        ("ppo: heads hidden fwd", (TN, H, 64), epochs),
        ("ppo: heads hidden dX + dW", (TN, 64, H), 2 * epochs),
    ]


def time_product(m: int, k: int, n: int, repeats: int, dtype: torch.dtype = torch.float32) -> float:
    """Median seconds of one m x k by k x n product (loops of calls for small ones)."""
    a, b = torch.randn(m, k, dtype=dtype), torch.randn(k, n, dtype=dtype)
    out = torch.empty(m, n, dtype=dtype)
    calls = max(1, int((2e8 if dtype == torch.float32 else 2e7) / (2 * m * k * n)))
    torch.mm(a, b, out=out)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            torch.mm(a, b, out=out)
        times.append((time.perf_counter() - t0) / calls)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, nargs="+", default=[2, 1])
    ap.add_argument("--rollouts-per-update", type=float, default=2.25,
                    help="ACCEL at replay probability 0.8: 1 trained + 1 edited + 0.25 new-level rollouts")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--steps", type=int, default=256)
    ap.add_argument("--envs", type=int, default=32)
    ap.add_argument("--epochs", type=int, default=5)
    ap.add_argument("--dtype", nargs="+", default=["fp32"], choices=["fp32", "bf16"])
    ap.add_argument("--setting", default="maze", choices=["maze", "lava"])
    args = ap.parse_args()
    from evo_ued.common.precision import native_bf16

    native = native_bf16(torch.device("cpu"))
    print(f"torch {torch.__version__}, CPU capability {torch.backends.cpu.get_cpu_capability()}, "
          f"native bf16: {'yes' if native else 'no (torch bf16 products are a slow fallback here)'}")
    if args.setting == "maze":
        # The paper's student: 16 x 3 x 3 conv output (144) + 5 direction features in, LSTM 256.
        plist = products(args.steps, args.envs, 256, 149, 75, args.epochs, args.rollouts_per_update)
    else:
        # The lava student: the centred 13 x 13 view's 16 x 11 x 11 conv output + 5; one new + one
        # replay + one edit rollout per update at replay probability 0.9 is about 2.1 rollouts.
        plist = products(args.steps, args.envs, 256, 1941, None, args.epochs, args.rollouts_per_update)
    for threads in args.threads:
        torch.set_num_threads(threads)
        totals = {}
        for dtype in args.dtype:
            print(f"\n== torch threads {threads}, {dtype}: each product alone, median of {args.repeats}")
            total = flops = 0.0
            for name, (m, k, n), count in plist:
                low = dtype == "bf16" and name in BF16_PRODUCTS
                t = time_product(m, k, n, args.repeats, torch.bfloat16 if low else torch.float32)
                total += t * count
                flops += 2 * m * k * n * count
                print(f"  {name:28s} {m:5d} x {k:5d} x {n:5d}  x {count:7.1f} {'bf16' if low else 'fp32'} "
                      f"{1e6 * t:9.1f} us ({2 * m * k * n / t / 1e9:5.1f} GFLOP/s)  {t * count:6.3f} s")
            print(f"  all products: {flops / 1e9:.1f} GFLOP in {total:.3f} s per update "
                  f"({flops / total / 1e9:.1f} GFLOP/s): the bound before any other work")
            totals[dtype] = total
        if len(totals) == 2:
            print(f"  bf16 bound / fp32 bound: {totals['bf16'] / totals['fp32']:.3f} "
                  f"({'native' if native else 'NOT native: the fallback kernel, not what a bf16 CPU runs'})")


if __name__ == "__main__":
    main()
