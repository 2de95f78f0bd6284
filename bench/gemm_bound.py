"""The matrix products of one student update, each timed alone at its own shape: a lower bound.

One ACCEL update at the paper's settings runs a fixed list of matrix products (below, with their
counts); everything else (nonlinearities, the conv, Adam, the environment, Python) comes on top.
Each product is timed in isolation with ``torch.mm`` at the given thread count (median of
``--repeats`` loops, operands hot in cache, which is the best case for the 32-row products), and the
sum is printed: no implementation on this BLAS can run an update faster than that.

    python bench/gemm_bound.py [--threads 2 1] [--rollouts-per-update 2.25] [--repeats 7]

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


def products(T: int, N: int, H: int, I: int, conv_in: int, epochs: int, rollouts: float) -> list[tuple[str, tuple[int, int, int], float]]:
    """(name, (M, K, N) of an M x K by K x N product, count per update)."""
    G = 4 * H
    TN = T * N
    acts = T * rollouts
    return [
        ("act: view conv", (N, conv_in, I - 5), acts),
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


def time_product(m: int, k: int, n: int, repeats: int) -> float:
    """Median seconds of one m x k by k x n product (loops of calls for small ones)."""
    a, b = torch.randn(m, k), torch.randn(k, n)
    out = torch.empty(m, n)
    calls = max(1, int(2e8 / (2 * m * k * n)))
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
    args = ap.parse_args()
    # The paper's student: 16 x 3 x 3 conv output (144) + 5 direction features in, LSTM 256.
    plist = products(args.steps, args.envs, 256, 149, 75, args.epochs, args.rollouts_per_update)
    for threads in args.threads:
        torch.set_num_threads(threads)
        print(f"\n== torch threads {threads}: each product alone, median of {args.repeats}")
        total = flops = 0.0
        for name, (m, k, n), count in plist:
            t = time_product(m, k, n, args.repeats)
            total += t * count
            flops += 2 * m * k * n * count
            print(f"  {name:28s} {m:5d} x {k:5d} x {n:5d}  x {count:7.1f}  {1e6 * t:9.1f} us "
                  f"({2 * m * k * n / t / 1e9:5.1f} GFLOP/s)  {t * count:6.3f} s")
        print(f"  all products: {flops / 1e9:.1f} GFLOP in {total:.3f} s per update "
              f"({flops / total / 1e9:.1f} GFLOP/s): the bound before any other work")


if __name__ == "__main__":
    main()
