#!/usr/bin/env python3
"""Speed versus accuracy (issue 8): image error against a uniform 16x16 stratified reference, and
the rays and time each way of making the image costs.

    python3 bench/accuracy.py --scene bunny --size 256 [--runs 3] [--ref-grid 16] [--quick]

Prints one JSON object. Every image is rendered by libkdrt (release build, through the ctypes
bindings) of the scene as bench/common.py sets it up (one point light, shadows, reflections).

Ways of making the image, each one point of the chart:
  progressive  the render job's interpolated image after each level, grid spacing 32 .. 1
               (kdrt_job, bilinear interpolation; the final level is the plain 1-sample image);
               rays and seconds are the job's own counts at that level
  lowres       a (W/k) x (H/k) render with the same camera, upscaled bilinearly to W x H (pixel
               centres aligned, edges clamped): the naive baseline at the same number of camera
               rays as progressive level k
  adaptive     the original design's adaptive supersampling at several thresholds (depth 2)
  jitter       n x n jittered samples per pixel
  uniform      n x n stratified samples per pixel (n = 1: the plain image)
  reference    uniform 16 x 16 (--ref-grid), against which all errors are measured

Errors are computed on the displayed image (linear RGB clamped to [0, 1], sRGB-encoded, as the
PNG writer does): mean absolute error over pixels and channels, PSNR = 10 log10(1 / MSE) and
FLIP (Andersson et al. 2020, NVIDIA's flip-evaluator package, LDR mode, 67 pixels per degree)
when the package is installed. Times are wall-clock seconds on the threads given (default 2);
each way is timed `runs` times (fewer when one run takes longer than --time-cap) and the median
is reported with min and max."""

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402

try:
    import flip_evaluator as _flip
except ImportError:  # FLIP is optional: MAE and PSNR are always reported
    _flip = None


def to_display(img):
    """Linear RGB -> sRGB-encoded floats in [0, 1] (IEC 61966-2-1), as the PNG writer encodes."""
    x = np.clip(np.nan_to_num(img.astype(np.float64), nan=0.0), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def image_errors(ref_disp, test_disp):
    d = test_disp - ref_disp
    mse = float(np.mean(d * d))
    out = {"mae": float(np.mean(np.abs(d))),
           "psnr": float(10 * np.log10(1.0 / mse)) if mse > 0 else float("inf")}
    if _flip is not None:
        _, mean_flip, _ = _flip.evaluate(ref_disp.astype(np.float32), test_disp.astype(np.float32),
                                         "LDR", inputsRGB=True, applyMagma=False)
        out["flip"] = float(mean_flip)
    return out


def upscale_bilinear(img, w, h):
    """Bilinear upscaling with aligned pixel centres: output pixel centre (x + 0.5) maps to
    source coordinate (x + 0.5) * sw / w - 0.5, clamped to the source's pixel centres."""
    sh, sw = img.shape[:2]

    def axis(n_out, n_in):
        s = np.clip((np.arange(n_out) + 0.5) * n_in / n_out - 0.5, 0, n_in - 1)
        i0 = np.floor(s).astype(np.int64)
        i1 = np.minimum(i0 + 1, n_in - 1)
        return i0, i1, (s - i0)

    y0, y1, fy = axis(h, sh)
    x0, x1, fx = axis(w, sw)
    fx = fx[None, :, None]
    fy = fy[:, None, None]
    top = img[y0][:, x0] * (1 - fx) + img[y0][:, x1] * fx
    bot = img[y1][:, x0] * (1 - fx) + img[y1][:, x1] * fx
    return (top * (1 - fy) + bot * fy).astype(np.float32)


def total_rays(st):
    return int(st.primary_rays + st.supersample_rays + st.shadow_rays + st.reflection_rays
               + st.refraction_rays)


def timed_render(kdrt, tree, camera, runs, time_cap, **opts):
    """Render up to `runs` times (stop early once a run took longer than time_cap); the image of
    the first run (renders are deterministic), its stats, and every run's seconds."""
    img, st = kdrt.render(tree, camera, return_stats=True, **opts)
    secs = [st.seconds]
    while len(secs) < runs and st.seconds < time_cap:
        _, st2 = kdrt.render(tree, camera, return_stats=True, **opts)
        secs.append(st2.seconds)
    return img, st, secs


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", default="bunny")
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--ref-grid", type=int, default=16)
    ap.add_argument("--time-cap", type=float, default=1.5,
                    help="stop repeating a measurement once one run took longer (seconds)")
    ap.add_argument("--quick", action="store_true", help="fewer thresholds and grids")
    ap.add_argument("--images", help="folder to write the reference and a few test images into")
    a = ap.parse_args()

    kdrt = common.import_kdrt()
    t0 = time.perf_counter()
    scene, camera, desc = common.setup_scene(kdrt, a.scene, size=a.size)
    tree = kdrt.Tree.build(scene)
    setup_s = time.perf_counter() - t0
    W = H = a.size
    base = dict(threads=a.threads, shadows=True)
    log = lambda *m: print("accuracy[%s]:" % a.scene, *m, file=sys.stderr, flush=True)  # noqa: E731

    # Warm-up: thread pool, caches, page faults in the tree.
    kdrt.render(tree, camera, **base)

    log("reference uniform %dx%d at %dx%d" % (a.ref_grid, a.ref_grid, W, H))
    ref, ref_st, ref_secs = timed_render(kdrt, tree, camera, 1, 0, aa_mode="uniform",
                                         aa_grid=a.ref_grid, **base)
    ref_disp = to_display(ref)
    if a.images:
        os.makedirs(a.images, exist_ok=True)
        kdrt.write_image(os.path.join(a.images, "%s-reference.png" % a.scene), ref)

    points = []

    def add(method, param, img, camera_rays, rays, secs, extra=None):
        e = image_errors(ref_disp, to_display(img))
        p = {"method": method, "param": param, "camera_rays": int(camera_rays), "rays": int(rays),
             "seconds": common.summary(secs), "seconds_all": secs}
        p.update(e)
        if extra:
            p.update(extra)
        points.append(p)
        log("%-11s %-8s camera rays %9d  rays %10d  %.3fs  MAE %.4f  PSNR %.2f%s" % (
            method, param, camera_rays, rays, p["seconds"]["median"], e["mae"], e["psnr"],
            "  FLIP %.4f" % e["flip"] if "flip" in e else ""))

    # Progressive render jobs: one job, `runs` frames; the images of the first frame.
    if common.jobs_available(kdrt):
        frames = []
        with common.ProgressiveJob(kdrt, tree, camera, threads=a.threads, grid_spacing=32,
                                   keep_images=True, shadows=True) as job:
            frames.append(job.frame())
            job._keep = False
            while len(frames) < a.runs and frames[-1]["seconds"] < a.time_cap:
                frames.append(job.frame())
        for i, lv in enumerate(frames[0]["levels"]):
            secs = [f["levels"][i]["seconds"] for f in frames]
            add("progressive", "s=%d" % lv["spacing"], lv["image"], lv["pixels_traced"], lv["rays"],
                secs, {"spacing": lv["spacing"]})
    else:
        log("no kdrt_job API in this library: progressive levels skipped")

    # Naive baseline: low resolution, upscaled.
    for k in ([32, 16, 8, 4, 2] if not a.quick else [16, 4, 2]):
        cam = kdrt.Camera(*camera.view, fov=camera.fov, width=max(1, W // k),
                          height=max(1, H // k))
        img, st, secs = timed_render(kdrt, tree, cam, a.runs, a.time_cap, **base)
        add("lowres", "1/%d" % k, upscale_bilinear(img, W, H),
            st.primary_rays + st.supersample_rays, total_rays(st), secs, {"factor": k})
        cam.close()

    for n in ([1, 2, 3, 4, 6, 8] if not a.quick else [1, 2, 4]):
        img, st, secs = timed_render(kdrt, tree, camera, a.runs, a.time_cap, aa_mode="uniform",
                                     aa_grid=n, **base)
        add("uniform", "%dx%d" % (n, n), img, st.primary_rays + st.supersample_rays,
            total_rays(st), secs, {"grid": n})
    for n in ([2, 3, 4, 6, 8] if not a.quick else [2, 4]):
        img, st, secs = timed_render(kdrt, tree, camera, a.runs, a.time_cap, aa_mode="jitter",
                                     aa_grid=n, seed=1, **base)
        add("jitter", "%dx%d" % (n, n), img, st.primary_rays + st.supersample_rays,
            total_rays(st), secs, {"grid": n})
    for thr in ([0.4, 0.2, 0.1, 0.05, 0.025, 0.0125] if not a.quick else [0.2, 0.1, 0.05]):
        img, st, secs = timed_render(kdrt, tree, camera, a.runs, a.time_cap, aa_mode="adaptive",
                                     aa_threshold=thr, aa_max_depth=2, **base)
        add("adaptive", "%g" % thr, img, st.primary_rays + st.supersample_rays, total_rays(st),
            secs, {"threshold": thr, "pixels_supersampled": int(st.pixels_supersampled)})
        if a.images and thr == 0.1:
            kdrt.write_image(os.path.join(a.images, "%s-adaptive-0.1.png" % a.scene), img)

    out = {"scene": desc, "size": [W, H], "threads": a.threads, "runs": a.runs,
           "time_cap_s": a.time_cap, "setup_s": setup_s,
           "error_space": "sRGB-encoded display values in [0, 1]",
           "flip": None if _flip is None else "flip-evaluator (LDR, 67 ppd)",
           "reference": {"method": "uniform", "grid": a.ref_grid,
                         "camera_rays": int(ref_st.primary_rays + ref_st.supersample_rays),
                         "rays": total_rays(ref_st), "seconds": ref_secs[0]},
           "points": points}
    json.dump(out, sys.stdout, indent=1)
    print()
    tree.close()
    scene.close()


if __name__ == "__main__":
    main()
