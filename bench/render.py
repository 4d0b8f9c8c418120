#!/usr/bin/env python3
"""Frame render times: thread scaling per OpenMP schedule and of progressive jobs, and scaling
with scene size (issues 5, 6 and 8).

    python3 bench/render.py [--threads-scenes bunny,showcase,dragon-1600k]
                            [--size-scenes dragon,dragon-400k,dragon-1600k]
                            [--size 512] [--runs 5] [--warmup 1] [--threads-max 2]

Prints one JSON object. Scenes are set up as in bench/common.py (the set-up of
tests/bench/bench_render.c: one point light, shadows, a mirror floor under bare meshes); the
dragons all use the camera fitted to dragon.obj's box, so the view is the same while the
triangle count grows 16-fold. Each scene is loaded and built once.

Thread scaling: kdrt_render() for every schedule (static, dynamic, guided) and 1..P threads,
the configurations interleaved run by run so that a shared machine's slow phases fall on all of
them; S(P) = T(1)/T(P) and E(P) = S(P)/P from the medians (per schedule, T(1) of that schedule).
Each run renders two frames back to back: the second is the frame time (frames that follow each
other, as in an animation or a viewer), the first, after a pause with OpenMP's threads asleep,
is kept as "after idle" beside it.
Progressive: one kdrt_job per thread count, frames restarted with the same camera: time to the
first (coarsest, spacing 32) image, to each level and to the final image, against the one-shot
kdrt_render() of the same frame (dynamic schedule). This is our own measurement through the
bindings because tests/bench/bench_render.c reports the best of N frames without spread and
prints no JSON."""

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402

SCHEDULES = ["static", "dynamic", "guided"]
# After kdrt_render() libgomp's idle threads spin for about 15 ms before they sleep; a job frame
# or a one-thread render started at once shares the cores with them (up to 1.6x slower on this
# 2-vCPU machine, whose vCPUs may be hyperthreads of one host core). A viewer runs only jobs, and
# a program renders with one thread count, so each render is followed by this pause before the
# next configuration is timed.
OMP_IDLE_S = 0.05


def rays_of(st):
    return int(st.primary_rays + st.supersample_rays + st.shadow_rays + st.reflection_rays
               + st.refraction_rays)


def log(*m):
    print("render:", *m, file=sys.stderr, flush=True)


def thread_scaling(kdrt, tree, camera, a):
    times = {(s, p): [] for s in SCHEDULES for p in range(1, a.threads_max + 1)}
    rays = None
    for s in SCHEDULES:  # warm-up of every configuration
        for p in range(1, a.threads_max + 1):
            for _ in range(a.warmup):
                kdrt.render(tree, camera, threads=p, schedule=s)
                time.sleep(OMP_IDLE_S)
    cold = {k: [] for k in times}
    for r in range(a.runs):
        for s in SCHEDULES:
            for p in range(1, a.threads_max + 1):
                # Two frames in a row: the first after the pause (OpenMP's threads asleep: on
                # this VM waking the second one costs up to a millisecond), the second as in an
                # animation or a viewer, whose frames follow each other. The second is the frame
                # time; the first is reported beside it.
                _, st0 = kdrt.render(tree, camera, return_stats=True, threads=p, schedule=s)
                _, st = kdrt.render(tree, camera, return_stats=True, threads=p, schedule=s)
                cold[(s, p)].append(st0.seconds)
                times[(s, p)].append(st.seconds)
                rays = rays_of(st)
                time.sleep(OMP_IDLE_S)   # the next configuration starts without spinning threads
    out = []
    for s in SCHEDULES:
        t1 = common.summary(times[(s, 1)])["median"]
        c1 = common.summary(cold[(s, 1)])["median"]
        for p in range(1, a.threads_max + 1):
            sm, cm = common.summary(times[(s, p)]), common.summary(cold[(s, p)])
            sp = t1 / sm["median"]
            out.append({"schedule": s, "threads": p, "seconds": sm, "seconds_all": times[(s, p)],
                        "rays": rays, "mrays_per_s": rays / sm["median"] / 1e6,
                        "speedup": sp, "efficiency": sp / p,
                        "after_idle_seconds": cm, "after_idle_seconds_all": cold[(s, p)],
                        "after_idle_efficiency": c1 / cm["median"] / p})
            log("  %-7s P=%d  %.4f s (min %.4f max %.4f)  S=%.3f E=%.3f; after idle %.4f s E=%.3f" % (
                s, p, sm["median"], sm["min"], sm["max"], sp, sp / p, cm["median"],
                c1 / cm["median"] / p))
    return out


def progressive_scaling(kdrt, tree, camera, a):
    if not common.jobs_available(kdrt):
        return None
    out = []
    t1 = None
    for p in range(1, a.threads_max + 1):
        oneshot = []
        with common.ProgressiveJob(kdrt, tree, camera, threads=p, grid_spacing=32) as job:
            frames = []
            for _ in range(a.warmup):
                job.frame()
                kdrt.render(tree, camera, threads=p)
                time.sleep(OMP_IDLE_S)
            for _ in range(a.runs):  # job frame and one-shot render alternate
                frames.append(job.frame())
                _, st = kdrt.render(tree, camera, return_stats=True, threads=p)
                oneshot.append(st.seconds)
                time.sleep(OMP_IDLE_S)
        levels = []
        for i, lv in enumerate(frames[0]["levels"]):
            secs = [f["levels"][i]["seconds"] for f in frames]
            levels.append({"spacing": lv["spacing"], "pixels_traced": lv["pixels_traced"],
                           "rays": lv["rays"], "seconds": common.summary(secs),
                           "balance": common.summary([f["levels"][i]["balance"] for f in frames])})
        final = common.summary([f["seconds"] for f in frames])
        one = common.summary(oneshot)
        if p == 1:
            t1 = final["median"]
        sp = t1 / final["median"]
        out.append({"threads": p, "first_image_s": levels[0]["seconds"], "final_s": final,
                    "final_all": [f["seconds"] for f in frames], "oneshot_s": one,
                    "oneshot_all": oneshot, "final_over_oneshot": final["median"] / one["median"],
                    # each job frame against the one-shot render right after it: the host's speed
                    # changes between runs (this 2-vCPU VM runs some minutes 1.5x faster than
                    # others), and a pair shares it more often than the two medians do
                    "final_over_oneshot_paired": common.summary(
                        [f["seconds"] / o for f, o in zip(frames, oneshot)]),
                    "speedup": sp, "efficiency": sp / p, "levels": levels})
        log("  job P=%d  first image %.4f s, final %.4f s, one-shot %.4f s, ratio %.3f (paired %.3f), S=%.3f" % (
            p, levels[0]["seconds"]["median"], final["median"], one["median"],
            final["median"] / one["median"], out[-1]["final_over_oneshot_paired"]["median"], sp))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--threads-scenes", default="bunny,showcase,dragon-1600k")
    ap.add_argument("--size-scenes", default="dragon,dragon-400k,dragon-1600k")
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--threads-max", type=int, default=2)
    a = ap.parse_args()
    kdrt = common.import_kdrt()
    tscenes = [s for s in a.threads_scenes.split(",") if s]
    sscenes = [s for s in a.size_scenes.split(",") if s]
    order = sscenes + [s for s in tscenes if s not in sscenes]
    dragon_box = None
    result = {"size": a.size, "runs": a.runs, "warmup": a.warmup, "threads_max": a.threads_max,
              "schedules": SCHEDULES, "thread_scaling": [], "size_scaling": [],
              "jobs": common.jobs_available(kdrt)}
    for name in order:
        log(name)
        t0 = time.perf_counter()
        bounds = dragon_box if name.startswith("dragon") else None
        scene, camera, desc = common.setup_scene(kdrt, name, camera_bounds=bounds, size=a.size)
        if name == "dragon":
            dragon_box = desc["bounds"]  # the mesh's own box, taken before the floor was added
        load_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        tree = kdrt.Tree.build(scene, threads=a.threads_max)
        build_s = time.perf_counter() - t0
        desc.update(load_s=load_s, build_s=build_s)
        if name in sscenes:
            p = a.threads_max
            for _ in range(a.warmup):
                kdrt.render(tree, camera, threads=p)
            secs = []
            for _ in range(a.runs):
                _, st = kdrt.render(tree, camera, return_stats=True, threads=p)
                secs.append(st.seconds)
            sm = common.summary(secs)
            result["size_scaling"].append(dict(desc, threads=p, seconds=sm, seconds_all=secs,
                                               rays=rays_of(st),
                                               mrays_per_s=rays_of(st) / sm["median"] / 1e6))
            log("  size scaling: %d triangles, %.4f s" % (desc["triangles"], sm["median"]))
        if name in tscenes:
            entry = dict(desc, configs=thread_scaling(kdrt, tree, camera, a))
            entry["progressive"] = progressive_scaling(kdrt, tree, camera, a)
            result["thread_scaling"].append(entry)
        tree.close()
        camera.close()
        scene.close()
    json.dump(result, sys.stdout, indent=1)
    print()


if __name__ == "__main__":
    main()
