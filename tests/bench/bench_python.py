"""Python overhead of Tree.intersect: rays/s through the wrapper vs the C batch call.

    KDRT_LIBRARY=build/lib/libkdrt.so PYTHONPATH=bindings/python \
        python3 tests/bench/bench_python.py [--scene FILE] [--rays N] [--repeat R] [--threads T]

The C figure times kdrt_tree_intersect_batch called through ctypes on a kdrt_ray_batch and
output arrays built once beforehand; the Python figure times the whole tree.intersect(o, d)
path (argument checks, batch struct, four fresh output arrays, the same C call). Both trace the
same rays (the camera's primary rays of a width x height image of the scene, N = width*height),
interleaved, best of R. Target: the wrapper within 10% of the C call. Exits 1 when it is not
and --check is given.
"""
import argparse
import ctypes
import math
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, os.path.join(ROOT, "bindings", "python"))

import kdrt  # noqa: E402
from kdrt import _lib  # noqa: E402


def default_scene():
    d = os.environ.get("KDRT_SCENES") or os.path.join(ROOT, "..", "shared", "scenes")
    p = os.path.join(d, "happy-buddha.obj")
    return p if os.path.exists(p) else None


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", default=default_scene(),
                    help="OBJ file (default: ../shared/scenes/happy-buddha.obj, else a sphere)")
    ap.add_argument("--rays", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--threads", type=int, default=0, help="0 = all cores")
    ap.add_argument("--check", action="store_true", help="exit 1 if the wrapper is >10%% slower")
    args = ap.parse_args()

    if args.scene:
        scene = kdrt.Scene.load(args.scene)
        name = os.path.basename(args.scene)
    else:
        sys.path.insert(0, os.path.join(ROOT, "tests", "python"))
        from meshes import icosphere
        scene = kdrt.Scene.from_arrays(*icosphere(6))
        name = "icosphere(6)"
    t0 = time.perf_counter()
    tree = kdrt.Tree.build(scene)
    build = time.perf_counter() - t0
    side = int(math.sqrt(args.rays))
    cam = kdrt.Camera(width=side, height=args.rays // side, fov=40)
    cam.fit(scene)
    o, d = cam.rays()
    n = len(o)

    # The C call on preallocated arrays.
    fn = _lib.C.handle.kdrt_tree_intersect_batch  # the bare ctypes function
    batch = _lib.kdrt_ray_batch(n, o.ctypes.data_as(_lib.f32p), d.ctypes.data_as(_lib.f32p),
                                None, None, 0.0, math.inf)
    t = np.empty(n, np.float32)
    prim = np.empty(n, np.int32)
    u = np.empty(n, np.float32)
    v = np.empty(n, np.float32)
    args_c = (tree._h, ctypes.byref(batch), t.ctypes.data, prim.ctypes.data, u.ctypes.data,
              v.ctypes.data, args.threads)

    def c_call():
        if fn(*args_c) != 0:
            raise kdrt._error(-1)

    def py_call():
        return tree.intersect(o, d, threads=args.threads)

    c_call()
    hits = py_call()  # warm-up, and the two paths agree
    assert np.array_equal(hits.prim, prim) and np.array_equal(hits.t, t)
    c_times, py_times = [], []
    for _ in range(args.repeat):
        for f, times in ((c_call, c_times), (py_call, py_times)):
            t0 = time.perf_counter()
            f()
            times.append(time.perf_counter() - t0)
    c_best, py_best = min(c_times), min(py_times)
    c_rate, py_rate = n / c_best, n / py_best
    ratio = py_rate / c_rate
    print("scene %s: %d triangles, tree built in %.2f s" % (name, scene.info.triangle_count,
                                                           build))
    print("rays: %d primary rays (%dx%d), %.1f%% hit, threads=%d, best of %d"
          % (n, cam.width, cam.height, 100 * np.mean(hits.prim >= 0), args.threads,
             args.repeat))
    print("C batch API (ctypes, preallocated): %8.2f Mrays/s  (%.1f ms)" % (c_rate / 1e6,
                                                                         1e3 * c_best))
    print("Python tree.intersect:              %8.2f Mrays/s  (%.1f ms)" % (py_rate / 1e6,
                                                                         1e3 * py_best))
    print("wrapper / C: %.3f  (overhead %.2f ms per call) -> %s"
          % (ratio, 1e3 * (py_best - c_best), "within 10%" if ratio >= 0.9 else "NOT within 10%"))
    tree.close()
    scene.close()
    cam.close()
    return 0 if ratio >= 0.9 or not args.check else 1


if __name__ == "__main__":
    sys.exit(main())
