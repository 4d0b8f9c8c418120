#!/usr/bin/env python3
"""Charts of the benchmark results (matplotlib, PNG), drawn from the JSON files bench/run.py
stores; no number comes from anywhere else.

    python3 bench/chart.py [RESULTS_DIR [IMAGE_DIR]]   (default bench/results -> docs/img)

speed_vs_accuracy.png   image error (log) against camera rays and against render time (log) for
                        progressive levels, the upscaled low-resolution baseline, adaptive,
                        jittered and uniform supersampling, per scene
scaling_scene_size.png  render time and time per ray against the triangle count (log axis: a
                        straight line is logarithmic growth), libkdrt and Embree
thread_scaling.png      speed-up on P threads per OpenMP schedule and of progressive jobs"""

import glob
import json
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

STYLE = {
    "progressive": dict(marker="o", ls="-", color="#d62728", label="progressive job levels 32..1"),
    "lowres": dict(marker="s", ls="--", color="#7f7f7f", label="low-res + bilinear upscale"),
    "adaptive": dict(marker="^", ls="-", color="#1f77b4", label="adaptive (thresholds)"),
    "jitter": dict(marker="v", ls="-", color="#2ca02c", label="jittered n×n"),
    "uniform": dict(marker="D", ls="-", color="#9467bd", label="uniform n×n"),
}


def _save(fig, imgdir, name):
    """Lay out, write imgdir/name (PNG, 110 dpi), close the figure; returns the path."""
    fig.tight_layout()
    path = os.path.join(imgdir, name)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

def load_results(results_dir):
    docs = {}
    for path in sorted(glob.glob(os.path.join(results_dir, "*.json"))):
        name = os.path.splitext(os.path.basename(path))[0]
        if name == "notes":
            continue
        with open(path) as f:
            docs[name] = json.load(f)
    return docs


def _series(points, method):
    pts = [p for p in points if p["method"] == method]
    if method in ("lowres",):
        pts.sort(key=lambda p: p["camera_rays"])
    return pts


def speed_vs_accuracy(docs, imgdir):
    acc = [d for n, d in sorted(docs.items()) if n.startswith("accuracy_")]
    acc.sort(key=lambda d: 0 if d["result"]["scene"]["scene"] == "bunny" else 1)
    if not acc:
        return None
    has_flip = all("flip" in p for d in acc for p in d["result"]["points"])
    cols = [("camera_rays", "flip" if has_flip else "mae"), ("camera_rays", "mae"),
            ("seconds", "flip" if has_flip else "mae")]
    if not has_flip:
        cols = cols[1:]
    fig, axes = plt.subplots(len(acc), len(cols), figsize=(5.2 * len(cols), 4.3 * len(acc)),
                             squeeze=False)
    names = {"flip": "FLIP (mean, LDR)", "mae": "mean absolute error (sRGB)"}
    for r, d in enumerate(acc):
        res = d["result"]
        pts = res["points"]
        sc = res["scene"]
        for c, (xk, yk) in enumerate(cols):
            ax = axes[r][c]
            for m, st in STYLE.items():
                s = _series(pts, m)
                if not s:
                    continue
                if xk == "seconds":
                    xs = [p["seconds"]["median"] for p in s]
                    lo = [p["seconds"]["median"] - p["seconds"]["min"] for p in s]
                    hi = [p["seconds"]["max"] - p["seconds"]["median"] for p in s]
                    ax.errorbar(xs, [p[yk] for p in s], xerr=[lo, hi], ms=5, lw=1.3,
                                capsize=2, **st)
                else:
                    ax.plot([p[xk] for p in s], [p[yk] for p in s], ms=5, lw=1.3, **st)
                if m in ("progressive", "adaptive") and c == 0:
                    for p in s:
                        ax.annotate(p["param"].replace("s=", ""), (p[xk], p[yk]), fontsize=7,
                                    xytext=(4, 3), textcoords="offset points", color=st["color"])
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.grid(True, which="both", alpha=0.25)
            ax.set_xlabel("camera rays (primary + supersample)" if xk == "camera_rays"
                          else "render time, s (median, min-max), %d threads" % res["threads"])
            ax.set_ylabel(names[yk])
            ref = res["reference"]
            ax.set_title("%s %dx%d (%s tris): %s vs %s" % (
                sc["scene"], res["size"][0], res["size"][1], format(sc["triangles"], ","),
                names[yk].split(" (")[0], "rays" if xk == "camera_rays" else "time"),
                fontsize=10)
            if r == 0 and c == 0:
                ax.legend(fontsize=8, loc="lower left")
        axes[r][0].text(0.99, 0.98, "reference: uniform %dx%d\n%s camera rays, %.1f s" % (
            ref["grid"], ref["grid"], format(ref["camera_rays"], ","), ref["seconds"]),
            transform=axes[r][0].transAxes, ha="right", va="top", fontsize=8,
            bbox=dict(facecolor="white", alpha=0.7, lw=0))
    fig.suptitle("libkdrt: image error against a uniform 16×16 reference vs cost (%s, commit %s)"
                 % (acc[0]["date"][:10], acc[0]["git"]["commit"][:8]), fontsize=11)
    return _save(fig, imgdir, "speed_vs_accuracy.png")


def _embree_by_scene(docs):
    out = {}
    for key in ("embree_outside", "embree_inside"):
        for s in (docs.get(key) or {}).get("result", []):
            out[s["scene"]] = s
    return out


def per_ray_us(scene, rays, query, threads, tracer):
    for s in scene["sets"]:
        if s["rays"] != rays:
            continue
        for q in s["queries"]:
            if q["query"] != query:
                continue
            for t in q["threads"]:
                if t["threads"] == threads and tracer + "_s" in t:
                    xs = sorted(t[tracer + "_s"])
                    med = xs[len(xs) // 2] if len(xs) % 2 else 0.5 * (xs[len(xs) // 2 - 1]
                                                                      + xs[len(xs) // 2])
                    return 1e6 * med / s["count"], 1e6 * xs[0] / s["count"], \
                        1e6 * xs[-1] / s["count"]
    return None


def scaling_scene_size(docs, imgdir):
    rd = docs.get("render")
    em = _embree_by_scene(docs)
    size_pts = rd["result"]["size_scaling"] if rd else []
    dragons = [em[k] for k in ("dragon.obj", "dragon-400k.obj.gz", "dragon-1600k.obj.gz")
               if k in em]
    if not size_pts and not dragons:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.3))
    ax = axes[0]
    if size_pts:
        xs = [p["triangles"] for p in size_pts]
        med = [p["seconds"]["median"] for p in size_pts]
        lo = [p["seconds"]["median"] - p["seconds"]["min"] for p in size_pts]
        hi = [p["seconds"]["max"] - p["seconds"]["median"] for p in size_pts]
        ax.errorbar(xs, med, yerr=[lo, hi], marker="o", capsize=3, color="#d62728",
                    label="kdrt_render %dx%d, %d threads" % (rd["result"]["size"],
                                                             rd["result"]["size"],
                                                             size_pts[0]["threads"]))
        for x, y, p in zip(xs, med, size_pts):
            ax.annotate(p["scene"], (x, y), fontsize=8, xytext=(4, -10), textcoords="offset points")
        ax.set_ylim(0, max(m + h for m, h in zip(med, hi)) * 1.25)
    ax.set_xscale("log")
    ax.set_xlabel("triangles (log scale)")
    ax.set_ylabel("frame time, s (median, min-max)")
    ax.set_title("Render time, same view, dragon 100k -> 1600k\n(a straight line on this axis "
                 "= logarithmic growth)", fontsize=10)
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(fontsize=8, loc="upper left")
    ax = axes[1]
    if dragons:
        xs = [s["triangles"] for s in dragons]
        for tracer, color in (("kdrt", "#d62728"), ("embree", "#1f77b4")):
            for rays, ls in (("primary", "-"), ("secondary", "--")):
                vals = [per_ray_us(s, rays, "closest", 1, tracer) for s in dragons]
                if any(v is None for v in vals):
                    continue
                ax.errorbar(xs, [v[0] for v in vals],
                            yerr=[[v[0] - v[1] for v in vals], [v[2] - v[0] for v in vals]],
                            marker="o", ls=ls, color=color, capsize=3,
                            label="%s, %s rays" % ("libkdrt" if tracer == "kdrt" else "Embree 3",
                                                   rays))
        ax.set_ylim(bottom=0)
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no bench_embree_secondary results\nfor the dragons in this run",
                transform=ax.transAxes, ha="center", va="center", color="grey")
    ax.set_xscale("log")
    ax.set_xlabel("triangles (log scale)")
    ax.set_ylabel("µs per closest-hit ray, 1 thread (median, min-max)")
    ax.set_title("Time per ray against scene size", fontsize=10)
    ax.grid(True, which="both", alpha=0.25)
    return _save(fig, imgdir, "scaling_scene_size.png")


def thread_scaling(docs, imgdir):
    rd = docs.get("render")
    if not rd or not rd["result"]["thread_scaling"]:
        return None
    res = rd["result"]
    P = res["threads_max"]
    scenes = res["thread_scaling"]
    groups = res["schedules"] + ["progressive job"]
    fig, ax = plt.subplots(figsize=(8, 4.2))
    width = 0.8 / len(groups)
    colors = ["#1f77b4", "#2ca02c", "#9467bd", "#d62728"]
    for gi, g in enumerate(groups):
        vals, errs = [], [[], []]
        for s in scenes:
            if g == "progressive job":
                pj = s.get("progressive") or []
                e = next((x for x in pj if x["threads"] == P), None)
                e1 = next((x for x in pj if x["threads"] == 1), None)
                if e and e1:
                    v = e1["final_s"]["median"] / e["final_s"]["median"]
                    lo = e1["final_s"]["min"] / e["final_s"]["max"]
                    hi = e1["final_s"]["max"] / e["final_s"]["min"]
                else:
                    v = lo = hi = float("nan")
            else:
                c1 = next(c for c in s["configs"] if c["schedule"] == g and c["threads"] == 1)
                cp = next(c for c in s["configs"] if c["schedule"] == g and c["threads"] == P)
                v = cp["speedup"]
                lo = c1["seconds"]["min"] / cp["seconds"]["max"]
                hi = c1["seconds"]["max"] / cp["seconds"]["min"]
            vals.append(v)
            errs[0].append(max(0.0, v - lo))
            errs[1].append(max(0.0, hi - v))
        xs = [i + (gi - (len(groups) - 1) / 2) * width for i in range(len(scenes))]
        ax.bar(xs, vals, width, yerr=errs, capsize=3, color=colors[gi % len(colors)], label=g)
    ax.axhline(P, color="black", lw=0.8, ls=":", label="ideal (%d)" % P)
    ax.axhline(1, color="grey", lw=0.6)
    ax.set_xticks(range(len(scenes)))
    ax.set_xticklabels(["%s\n%s tris" % (s["scene"], format(s["triangles"], ",")) for s in scenes])
    ax.set_ylabel("speed-up S(%d) = T(1)/T(%d)\n(bars: from medians; whiskers: extremes)" % (P, P))
    ax.set_title("Thread scaling, %dx%d frames (load average during the run: %s)" % (
        res["size"], res["size"], " / ".join(str(x) for x in rd["load_before"]["loadavg_1_5_15"])),
        fontsize=10)
    ax.legend(fontsize=8, ncol=3)
    ax.grid(True, axis="y", alpha=0.25)
    return _save(fig, imgdir, "thread_scaling.png")


def draw_all(results_dir, imgdir):
    docs = load_results(results_dir)
    os.makedirs(imgdir, exist_ok=True)
    out = {}
    for name, fn in (("speed_vs_accuracy", speed_vs_accuracy),
                     ("scaling_scene_size", scaling_scene_size),
                     ("thread_scaling", thread_scaling)):
        try:
            out[name] = fn(docs, imgdir)
        except (KeyError, ValueError, StopIteration, TypeError) as exc:
            print("chart: %s not drawn: %r" % (name, exc), file=sys.stderr)
            out[name] = None
    return out


if __name__ == "__main__":
    rdir = sys.argv[1] if len(sys.argv) > 1 else os.path.join(HERE, "results")
    idir = sys.argv[2] if len(sys.argv) > 2 else os.path.join(ROOT, "docs", "img")
    for k, v in draw_all(rdir, idir).items():
        print(k, v)
