"""Benchmark of the inter-body broad phase (msm.dem.neighbors.find_pairs).

Scene: clumps of 10 sub-spheres (radius 3 mm, centres 1 mm apart along a random
direction) at a packing of about 30 % solid fraction in a cube whose side grows
with the number of spheres (constant density), skin 0.5 mm.  Prints the median
time per call and the best of
``--repeat`` calls (compile excluded; the best is the least disturbed by other
work on a shared machine), pairs per call, pairs/s, spheres/s, and the scaling
between sizes (computed from the best times).  Set ``NUMBA_NUM_THREADS`` to
choose the thread count.  Last, the sphere-mesh contact kernel
(msm.dem.meshsurface) for 10,000 spheres over a floor of 20,000 triangles.  Run: ``python benchmarks/bench_neighbors.py``
(``--sizes 10000 100000 --repeat 7``).
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np


def scene(n_spheres: int, seed: int = 0, per_body: int = 10, radius: float = 3e-3):
    rng = np.random.default_rng(seed)
    n_bodies = n_spheres // per_body
    vol_body = per_body * 4 / 3 * np.pi * radius ** 3 * 0.5  # sub-spheres overlap
    side = (n_bodies * vol_body / 0.3) ** (1 / 3)
    com = rng.uniform(0.0, side, (n_bodies, 3))
    axis = rng.normal(size=(n_bodies, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    offs = (np.arange(per_body) - (per_body - 1) / 2) * 1e-3
    x = (com[:, None, :] + offs[None, :, None] * axis[:, None, :]).reshape(-1, 3)
    r = np.full(x.shape[0], radius)
    body = np.repeat(np.arange(n_bodies), per_body)
    return x, r, body


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--skin", type=float, default=0.5e-3)
    args = ap.parse_args(argv)
    import numba

    from msm.dem.neighbors import find_pairs

    t0 = time.perf_counter()
    x, r, b = scene(100)
    find_pairs(x, r, b, args.skin)
    print(f"compile (or cache load): {time.perf_counter() - t0:.2f} s;"
          f" numba threads: {numba.get_num_threads()}")
    rows = []
    for s in args.sizes:
        x, r, b = scene(s)
        pairs, buf = find_pairs(x, r, b, args.skin)
        times = []
        for _ in range(args.repeat):
            t = time.perf_counter()
            pairs, buf = find_pairs(x, r, b, args.skin, buffer=buf)
            times.append(time.perf_counter() - t)
        med = statistics.median(times)
        best = min(times)
        rows.append((s, best))
        print(f"S = {s:>7d} spheres: {med * 1e3:8.2f} ms/call (median of {args.repeat}; "
              f"best {best * 1e3:.2f} ms), "
              f"{len(pairs):>8d} pairs, {len(pairs) / med / 1e6:7.2f} M pairs/s, "
              f"{s / med / 1e6:6.2f} M spheres/s")
    for (s0, t0_), (s1, t1) in zip(rows, rows[1:]):
        ratio = (t1 / t0_) / (s1 / s0)
        print(f"scaling {s0} -> {s1} spheres (x{s1 / s0:.0f}): best time x{t1 / t0_:.2f}, "
              f"{ratio:.2f} times linear ({'linear' if ratio < 1.3 else 'NOT linear'} "
              f"within 30 %; n log n would be x{s1 / s0 * np.log(s1) / np.log(s0):.1f})")
    mesh_bench(repeat=args.repeat)


def mesh_bench(n_spheres=10_000, repeat=7):
    """Sphere-mesh contacts: a bed of spheres on a flat floor of 20,000 triangles."""
    from msm.dem.meshsurface import MeshSurface

    n = 100  # 100 x 100 squares, 2 triangles each, over 1 m x 1 m
    xs = np.linspace(0.0, 1.0, n + 1)
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    v = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], 1)
    a = (np.arange(n)[:, None] * (n + 1) + np.arange(n)[None, :]).ravel()
    f = np.concatenate([np.stack([a, a + n + 1, a + n + 2], 1), np.stack([a, a + n + 2, a + 1], 1)])
    surf = MeshSurface(v, f)
    rng = np.random.default_rng(0)
    r = np.full(n_spheres, 3e-3)
    c = np.column_stack([rng.uniform(0, 1, (n_spheres, 2)), rng.uniform(0.0, 0.01, n_spheres)])
    out = surf.contacts(c, r)
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        out = surf.contacts(c, r)
        times.append(time.perf_counter() - t)
    best = min(times)
    print(f"mesh: {n_spheres} spheres over {surf.n_faces} triangles, grid broad phase: "
          f"{statistics.median(times) * 1e3:.2f} ms/call (median; best {best * 1e3:.2f} ms), "
          f"{len(out['depth'])} contacts, {n_spheres / best / 1e6:.2f} M sphere queries/s")
    for label, fn in (("Verlet candidate build (skin 0.5 mm)",
                       lambda: surf.candidates(c, r, 0.5e-3)),
                      ("contacts from the candidates", None)):
        if fn is None:
            cand = surf.candidates(c, r, 0.5e-3)
            fn = lambda: surf.contacts(c, r, candidates=cand)  # noqa: E731
        fn()
        times = []
        for _ in range(repeat):
            t = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t)
        print(f"mesh: {label}: {statistics.median(times) * 1e3:.2f} ms/call "
              f"(median; best {min(times) * 1e3:.2f} ms)")


if __name__ == "__main__":
    main()
